"""Peer benchmark: each preset as one vitped-1 file (seeded random weights from
`vitped init`), run on JAX (XLA, CPU) two ways and by `vitped bench
--backend cpu` on the same machine, interleaved (Keras, plain JAX, vitped,
Keras, ...) so that all see the same load:
- the Keras reference (tools/vitped_keras), jitted through
  `stateless_call`;
- plain JAX, no Keras: the standard-op graph of tools/onnx_export.py as one
  jax.numpy function (tools/jax_onnx.py), checked against `vitped run`
  (probabilities within 1e-4) before it is timed.
Prints clips/s per preset and batch and vitped's ratio to the faster JAX,
as a Markdown table.

    tools/.venv/bin/pip install -r tools/requirements.txt
    KERAS_BACKEND=jax tools/.venv/bin/python tools/bench_jax.py [--seconds 3] [--rounds 2]

Inputs are uniform random of each stream's shape: the models' cost does not
depend on the values. The best of the rounds is kept for each side.
`--before OLD_VITPED` also times an older vitped binary in the same rounds
(a before/after table), and `--gpu` each binary's GPU backend too (the
adapter `vitped info` chooses, lavapipe on a machine without a GPU).
"""

import argparse
import glob
import json
import os
import subprocess
import sys
import time

os.environ.setdefault("KERAS_BACKEND", "jax")

import jax
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from vitped_keras import build, load  # noqa: E402
from vitped_keras import config as C  # noqa: E402
from vitped_keras.load_weights import load_weights  # noqa: E402
import jax_onnx  # noqa: E402
import onnx_export  # noqa: E402
from peer_inputs import inputs_for, vitped_probabilities  # noqa: E402

# The batches the performance issue asks for; spatiotemporal-224 is too big for 32.
BATCHES = {"spatiotemporal-224": [1, 4]}
DEFAULT_BATCHES = [1, 32]


# Both sides are timed alike, as `vitped bench` times: at least MIN_RUNS
# timed runs and --seconds after a warm-up, the median run.
MIN_RUNS = 20

def jax_runner(path):
    """A function of the batch size giving clips/s over `seconds` of jitted calls."""
    cfg = load(open_config(path))
    model = build(cfg)
    load_weights(model, path)
    tv = [v.value for v in model.trainable_variables]
    ntv = [v.value for v in model.non_trainable_variables]
    fn = jax.jit(lambda tv, ntv, x: model.stateless_call(tv, ntv, x, training=False)[0])
    rng = np.random.default_rng(0)

    def run(batch, seconds):
        x = {}
        for m in C.members(cfg):
            for s in m["streams"]:
                x[s["name"]] = rng.random((batch, *C.input_shape(s, m["frames"])), np.float32)
        fn(tv, ntv, x).block_until_ready()  # compile and warm up
        times = []
        start = time.perf_counter()
        while time.perf_counter() - start < seconds or len(times) < MIN_RUNS:
            t = time.perf_counter()
            fn(tv, ntv, x).block_until_ready()
            times.append(time.perf_counter() - t)
        return batch / float(np.median(times))

    return run


def plain_jax_runner(vitped, model, onnx_path):
    """Plain JAX of `model` (its ONNX export as jax.numpy), checked against
    vitped; a function of the batch size giving clips/s, and the check's diff."""
    shapes = onnx_export.export(model, onnx_path)
    fn = jax_onnx.jax_function(onnx_path)
    x = inputs_for(shapes, 8)
    diff = float(np.max(np.abs(np.asarray(fn(x)) - vitped_probabilities(vitped, model, x))))
    if diff > 1e-4:
        raise SystemExit(f"{model}: plain JAX and vitped differ by {diff:.2e} (> 1e-4): not timed")

    def run(batch, seconds):
        x = {k: jax.numpy.asarray(v) for k, v in inputs_for(shapes, batch).items()}
        fn(x).block_until_ready()  # compile and warm up
        times = []
        start = time.perf_counter()
        while time.perf_counter() - start < seconds or len(times) < MIN_RUNS:
            t = time.perf_counter()
            fn(x).block_until_ready()
            times.append(time.perf_counter() - t)
        return batch / float(np.median(times))

    return run, diff


def open_config(path):
    from safetensors import safe_open
    with safe_open(path, "np") as f:
        return json.dumps(json.loads(f.metadata()["vitped.config"]))


def vitped_run(vitped, preset, batch, seconds, per_run_s, backend="cpu", configs=None):
    # Timed as the JAX side is: at least MIN_RUNS runs and `seconds` (a
    # software GPU's few slow runs: as many as fit, at least 3).
    runs = MIN_RUNS if backend == "cpu" else max(3, min(MIN_RUNS, int(seconds / max(per_run_s, 1e-4))))
    cmd = [vitped, "bench", "--preset", preset, "--batch", str(batch), "--backend", backend,
           "--json", "--runs", str(runs), "--min-seconds", str(seconds)]
    if configs:
        cmd += ["--configs", configs]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True)
    row = json.loads(out.stdout)[0]
    return row["clips_per_s"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", default=os.path.join(HERE, "..", "weights", "configs"))
    ap.add_argument("--preset", action="append", help="file stem in --configs (repeatable; default all)")
    ap.add_argument("--seconds", type=float, default=3.0, help="per side, round, preset and batch")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--vitped", default=os.path.join(HERE, "..", "target", "release", "vitped"))
    ap.add_argument("--json", help="also write the rows here")
    ap.add_argument("--before", help="an older vitped binary to time in the same rounds")
    ap.add_argument("--gpu", action="store_true", help="also time --backend gpu of each binary")
    args = ap.parse_args()
    presets = args.preset or sorted(os.path.splitext(os.path.basename(p))[0]
                                    for p in glob.glob(os.path.join(args.configs, "*.json")))
    cache = os.path.join(HERE, ".cache", "bench")
    os.makedirs(cache, exist_ok=True)
    rows = []
    print(f"JAX {jax.__version__} on {jax.devices()[0].platform}, {os.cpu_count()} CPUs", file=sys.stderr)
    sides = [("vitped CPU", args.vitped, "cpu")]
    if args.gpu:
        sides.append(("vitped GPU", args.vitped, "gpu"))
    if args.before:
        sides.insert(0, ("before CPU", args.before, "cpu"))
        if args.gpu:
            sides.insert(1, ("before GPU", args.before, "gpu"))
    head = " | ".join(f"{name} clips/s" for name, _, _ in sides)
    print(f"| preset | batch | Keras on JAX clips/s | plain JAX clips/s | {head} | vitped CPU / best JAX |")
    print("| --- | --- | --- | --- |" + " --- |" * len(sides) + " --- |")
    for preset in presets:
        path = os.path.join(cache, f"{preset}.safetensors")
        subprocess.run([args.vitped, "init", "--config", os.path.join(args.configs, f"{preset}.json"),
                        "--seed", "1", "--out", path], check=True, capture_output=True)
        run = jax_runner(path)
        plain, diff = plain_jax_runner(args.vitped, path, os.path.join(cache, f"{preset}.onnx"))
        for batch in BATCHES.get(preset, DEFAULT_BATCHES):
            best_keras, best_plain, best = 0.0, 0.0, [0.0] * len(sides)
            for _ in range(args.rounds):
                best_keras = max(best_keras, run(batch, args.seconds))
                best_plain = max(best_plain, plain(batch, args.seconds))
                j = max(best_keras, best_plain)
                for i, (_, binary, backend) in enumerate(sides):
                    # GPU runs are slow on software adapters: fewer of them.
                    secs = args.seconds if backend == "cpu" else args.seconds / 2
                    v = vitped_run(binary, preset, batch, secs, batch / max(j, 1e-9), backend, args.configs)
                    best[i] = max(best[i], v)
            cpu = best[[n for n, _, _ in sides].index("vitped CPU")]
            best_jax = max(best_keras, best_plain)
            rows.append({"preset": preset, "batch": batch, "keras_clips_per_s": best_keras,
                         "plain_jax_clips_per_s": best_plain, "plain_jax_max_abs_diff": diff,
                         **{name: v for (name, _, _), v in zip(sides, best)}, "ratio": cpu / best_jax})
            cells = " | ".join(f"{v:,.1f}" for v in best)
            print(f"| {preset} | {batch} | {best_keras:,.1f} | {best_plain:,.1f} | {cells} | "
                  f"{cpu / best_jax:.2f}× |", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
