"""Tunes the shipped non-visual models on JAAD's val split (never test):
trains each variant with tools/train.py and writes val metrics to a CSV.

    KERAS_BACKEND=jax tools/.venv/bin/python tools/sweep.py --jaad ../shared/jaad --subset all
"""

import argparse
import csv
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))

BASE = {"format": "vitped-1", "frames": 16, "fusion": {"kind": "gap"}}
FEATURES = {"bbox-only": (["bbox"], "code"), "nonvisual": (["bbox", "center", "speed"], "onehot")}
# (tag, stream overrides, fusion, dropout)
VARIANTS = [
    ("d64-l2", {}, None, 0.0),
    ("d64-l2-drop0.1", {}, None, 0.1),
    ("d32-l1", {"d_model": 32, "heads": 2, "layers": 1, "mlp_dim": 64}, None, 0.0),
    ("d128-l4-drop0.1", {"d_model": 128, "heads": 4, "layers": 4, "mlp_dim": 256}, None, 0.1),
    ("d64-l2-cls-drop0.1", {"cls": True, "pool": "cls"}, {"kind": "concat_ffn", "hidden": [64]}, 0.1),
    ("d64-l2-learned-drop0.1", {"pos_encoding": "learned"}, None, 0.1),
    ("d64-l2-speedcode-drop0.1", {"speed_encoding": "code"}, None, 0.1),
    # second round, around the first round's best (d32-l1) on jaad_all
    ("d32-l1-drop0.1", {"d_model": 32, "heads": 2, "layers": 1, "mlp_dim": 64}, None, 0.1),
    ("d16-l1", {"d_model": 16, "heads": 2, "layers": 1, "mlp_dim": 32}, None, 0.0),
    ("d32-l2", {"d_model": 32, "heads": 2, "layers": 2, "mlp_dim": 64}, None, 0.0),
    ("d32-l1-speedcode", {"d_model": 32, "heads": 2, "layers": 1, "mlp_dim": 64,
                          "speed_encoding": "code"}, None, 0.0),
]


def config(kind, over, fusion):
    feats, speed = FEATURES[kind]
    s = {"kind": "nonvisual", "name": "bbox" if kind == "bbox-only" else "nonvisual",
         "features": feats, "normalize": True, "d_model": 64, "heads": 4, "layers": 2,
         "mlp_dim": 128, "pool": "mean"}
    if "speed" in feats:
        s["speed_encoding"] = speed
    s.update(over)
    return {**BASE, "name": kind, "streams": [s], "fusion": fusion or BASE["fusion"]}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jaad", required=True)
    ap.add_argument("--subset", choices=["all", "beh"], default="all")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", help="comma-separated tags to run (default: all)")
    ap.add_argument("--out", default=os.path.join(HERE, ".cache", "sweep"))
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rows = []
    for kind in FEATURES:
        for tag, over, fusion, dropout in VARIANTS:
            if kind == "bbox-only" and "speed" in tag:
                continue
            if args.variants and tag not in args.variants.split(","):
                continue
            name = f"{kind}-{tag}-{args.subset}"
            cfg_path = os.path.join(args.out, f"{name}.json")
            with open(cfg_path, "w") as f:
                json.dump(config(kind, over, fusion), f, indent=1)
            out = os.path.join(args.out, f"{name}.safetensors")
            r = subprocess.run([sys.executable, os.path.join(HERE, "train.py"), "--config", cfg_path,
                                "--jaad", args.jaad, "--subset", args.subset, "--out", out,
                                "--seed", str(args.seed), "--dropout", str(dropout), "--verbose", "0"],
                               capture_output=True, text=True)
            if r.returncode:
                print(r.stderr[-2000:], file=sys.stderr)
                continue
            rec = json.loads(r.stdout.strip().splitlines()[-1])
            row = {"variant": name, "epochs": rec["epochs_run"], "val_loss": rec["val_loss"], **rec["val"]}
            rows.append(row)
            print(" ".join(f"{k}={v}" for k, v in row.items()), flush=True)
    path = os.path.join(args.out, f"sweep-{args.subset}.csv")
    new = not os.path.exists(path)
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        if new:
            w.writeheader()
        w.writerows(rows)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
