"""Writes tests/fixtures/golden/*.safetensors: per case a vitped-1 model (its
tensors and config), the inputs (`golden.input.{stream}`) and what Keras
computed from them (`golden.output.probability` and the engine's tap names,
e.g. `golden.output.streams.a.tokens`). tests/golden.rs runs every case on the
engine's CPU and GPU backends.

    KERAS_BACKEND=jax tools/.venv/bin/python tools/make_golden.py [--out DIR]
"""

import argparse
import json
import os
import sys

os.environ.setdefault("KERAS_BACKEND", "jax")

import jax
import keras
import numpy as np
from safetensors.numpy import save_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from vitped_keras import build, complete, export, tensors  # noqa: E402
from vitped_keras.vivit_example import example_model, import_model  # noqa: E402

BATCH = 3


def nv(name, **kw):
    return {"kind": "nonvisual", "name": name, "features": ["bbox", "center", "speed"],
            "d_model": 16, "heads": 2, "layers": 2, "mlp_dim": 24, **kw}


def vv(name, **kw):
    return {"kind": "vivit", "name": name, "input": "local_context", "image_size": [32, 32],
            "tubelet": [2, 8, 8], "d_model": 16, "heads": 2, "mlp_dim": 20, "layers": 1, **kw}


def model(streams, fusion=None, **top):
    return {"frames": 4, **top, "streams": streams,
            "fusion": fusion or {"kind": "gap"}}


ST = {"arch": "spatiotemporal"}
FA = {"arch": "factorised", "temporal_layers": 1}

CASES = {
    "nv_linear_sinusoidal_mean": model([nv("a")]),
    "nv_ft_learned_cls_gelu_both_tanh": model(
        [nv("a", tokenizer="ft", pos_encoding="learned", pool="cls", mlp="gelu_both")],
        {"kind": "concat_ffn", "hidden": [8]}, gelu="tanh"),
    "nv_causal_last_nopos_raw_onehot": model(
        [nv("a", causal=True, pool="last", pos_encoding="none", normalize=False,
            speed_encoding="onehot", features=["bbox", "pose", "speed"])],
        {"kind": "concat_ffn", "hidden": []}, norm_eps=1e-5),
    "nv_cls_mean_causal_learned": model([nv("a", cls=True, causal=True, pos_encoding="learned")]),
    "vivit_spatiotemporal_learned_mean": model([vv("v", **ST)]),
    "vivit_spatiotemporal_cls_sinusoidal_gelu_both": model(
        [vv("v", **ST, cls=True, pool="cls", pos_encoding="sinusoidal", mlp="gelu_both")],
        {"kind": "concat_ffn", "hidden": [8]}),
    "vivit_factorised_learned_mean": model([vv("v", **FA)]),
    "vivit_factorised_cls_sinusoidal": model(
        [vv("v", **FA, cls=True, pool="cls", pos_encoding="sinusoidal")],
        {"kind": "concat_ffn", "hidden": []}),
    "fusion_transformer": model(
        [nv("a", pool="none", cls=True), vv("v", **FA, pool="none")],
        {"kind": "transformer", "d_model": 12, "heads": 3, "layers": 1, "mlp_dim": 16}),
    "fusion_lstm": model(
        [nv("a", pool="none"), vv("v", **ST, pool="none", cls=True)],
        {"kind": "lstm", "proj_dim": 10, "hidden_size": 7}),
    "fusion_concat_ffn_two_streams": model(
        [nv("a", features=["bbox"]), vv("g", **ST, input="global_context")],
        {"kind": "concat_ffn", "hidden": [12, 8]}),
    "ensemble": {"name": "ensemble", "ensemble": [
        model([nv("a")]),
        model([nv("a", pool="cls", cls=True)], {"kind": "concat_ffn", "hidden": [6]}),
        model([nv("b", features=["bbox"], causal=True, pool="last")],
              {"kind": "concat_ffn", "hidden": []}),
    ]},
}
F16_CASE = "nonvisual_f16"
CASES[F16_CASE] = model([nv("a", features=["bbox", "center", "pose", "speed"],
                            speed_encoding="onehot")], {"kind": "concat_ffn", "hidden": [16]})
for c in CASES.values():
    c["format"] = "vitped-1"


def randomize(m, rng):
    """Every weight random (non-zero biases too), so that a layout slip shows."""
    for v in m.weights:
        shape = tuple(v.shape)
        path = v.path
        if path.endswith("gamma"):
            val = 1.0 + 0.1 * rng.standard_normal(shape)
        elif len(shape) == 1 or "token" in path or "table" in path or "embeddings" in path:
            val = 0.2 * rng.standard_normal(shape)
        else:
            if any(k in path for k in ("query", "key/", "value")) and len(shape) == 3:
                fan_in = shape[0]
            elif path.endswith("tokenizer/weight") or path.endswith("embed/weight"):
                fan_in = 1
            else:
                fan_in = int(np.prod(shape[:-1]))
            val = rng.standard_normal(shape) / np.sqrt(fan_in)
        v.assign(val.astype(np.float32))


def to_f16(m):
    for v in m.weights:
        v.assign(np.asarray(v.numpy(), np.float16).astype(np.float32))


def inputs_for(m, rng):
    out = {}
    for i in m.inputs:
        shape = (BATCH,) + tuple(i.shape[1:])
        if len(shape) == 5:
            out[i.name] = rng.uniform(0, 1, shape).astype(np.float32)
        else:
            out[i.name] = (3.0 * rng.standard_normal(shape)).astype(np.float32)
    return out


def versions():
    return {"golden.keras": keras.__version__, "golden.jax": jax.__version__,
            "golden.backend": keras.backend.backend()}


def write(path, model_tensors, cfg, inputs, outputs, dtype, case):
    body = {k: np.ascontiguousarray(v.astype(np.float16 if dtype == "f16" else np.float32))
            for k, v in model_tensors.items()}
    for k, v in inputs.items():
        body[f"golden.input.{k}"] = np.ascontiguousarray(v, np.float32)
    for k, v in outputs.items():
        body[f"golden.output.{k}"] = np.ascontiguousarray(np.asarray(v), np.float32)
    meta = {"vitped.config": json.dumps(cfg), "golden.case": case, **versions()}
    save_file(body, path, metadata=meta)
    return os.path.getsize(path)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--out", default=os.path.join(here, "..", "tests", "fixtures", "golden"))
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    total = 0
    for n, (case, cfg) in enumerate(CASES.items()):
        keras.utils.set_random_seed(n)
        rng = np.random.default_rng(1000 + n)
        m = build(cfg, taps=True)
        randomize(m, rng)
        dtype = "f16" if case == F16_CASE else "f32"
        if dtype == "f16":
            to_f16(m)
        x = inputs_for(m, rng)
        y = m.predict(x, verbose=0)
        total += write(os.path.join(args.out, f"{case}.safetensors"), tensors(m),
                       complete(cfg), x, y, dtype, case)
        print(f"{case}: p = {np.round(y['probability'].ravel(), 4)}")

    case = "keras_vivit_example_import"
    keras.utils.set_random_seed(99)
    rng = np.random.default_rng(99)
    ex = example_model(input_shape=(4, 32, 32, 3), patch_size=(2, 8, 8), embed_dim=16,
                       num_heads=2, transformer_layers=2, num_classes=2)
    randomize(ex, rng)
    x = rng.uniform(0, 1, (BATCH, 4, 32, 32, 3)).astype(np.float32)
    probs = ex.predict(x, verbose=0)[:, 1]  # softmax class 1 = crossing
    pooled = keras.Model(ex.inputs, ex.layers[-2].output).predict(x, verbose=0)
    cfg, t = import_model(ex, name="v", input_kind="local_context")
    total += write(os.path.join(args.out, f"{case}.safetensors"), t, cfg, {"v": x},
                   {"probability": probs, "streams.v.pooled": pooled}, "f32", case)
    print(f"{case}: p = {np.round(probs, 4)}")
    print(f"{len(CASES) + 1} cases, {total / 1e6:.2f} MB in {os.path.normpath(args.out)}")


if __name__ == "__main__":
    main()
