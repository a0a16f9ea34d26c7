"""End-to-end check of the Keras path (documented, not in CI): build a Keras
model from a config, export it, run the engine on it with `vitped run`, and
compare the engine's probabilities with Keras's.

    KERAS_BACKEND=jax tools/.venv/bin/python tools/check_export.py [--config C.json] [--backend cpu|gpu]
"""

import argparse
import os
import subprocess
import sys
import tempfile

os.environ.setdefault("KERAS_BACKEND", "jax")

import keras
import numpy as np
from safetensors.numpy import load_file, save_file

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from vitped_keras import build, export, load  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=os.path.join(HERE, "..", "weights", "configs", "small-multimodal.json"))
    ap.add_argument("--backend", default="cpu")
    ap.add_argument("--samples", type=int, default=5)
    ap.add_argument("--vitped", default=os.path.join(HERE, "..", "target", "release", "vitped"))
    args = ap.parse_args()
    keras.utils.set_random_seed(0)
    cfg = load(args.config)
    model = build(cfg)
    rng = np.random.default_rng(0)
    x = {}
    for i in model.inputs:
        shape = (args.samples,) + tuple(i.shape[1:])
        x[i.name] = (rng.uniform(0, 1, shape) if len(shape) == 5 else 10 * rng.standard_normal(shape)).astype(np.float32)
    want = model.predict(x, verbose=0).ravel()
    with tempfile.TemporaryDirectory() as d:
        w, xi, out = (os.path.join(d, n) for n in ("model.safetensors", "inputs.safetensors", "out.safetensors"))
        export(model, cfg, w)
        save_file(x, xi)
        subprocess.run([args.vitped, "run", "--weights", w, "--inputs", xi, "--out", out,
                        "--backend", args.backend], check=True)
        got = load_file(out)["probability"]
    err = float(np.max(np.abs(got - want)))
    print(f"{os.path.basename(args.config)}: Keras {np.round(want, 5)}")
    print(f"{' ' * len(os.path.basename(args.config))}  vitped {np.round(got, 5)}  max |diff| {err:.1e}")
    if err > 1e-4:
        sys.exit(f"FAIL: the engine differs from Keras by {err:.1e} (> 1e-4)")
    print("OK")


if __name__ == "__main__":
    main()
