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
FEATURES = {
    "bbox-only": (["bbox"], "code"),
    "nonvisual": (["bbox", "center", "speed"], "onehot"),
    # Context features (docs/JAAD.md): the scene, the pedestrian's appearance, both.
    "scene": (["bbox", "center", "speed", "ped_crossing", "ped_sign", "stop_sign",
               "traffic_light", "road_type"], "onehot"),
    "appearance": (["bbox", "center", "speed", "orientation", "carrying"], "onehot"),
    "context": (["bbox", "center", "speed", "ped_crossing", "ped_sign", "stop_sign",
                 "traffic_light", "road_type", "orientation", "carrying"], "onehot"),
}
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
    # third round, with the context features: the paper's Ours 9 (causal mask,
    # last token) and Ours 8 (FT tokenizer), and no class weights.
    ("d32-l1-causal", {"d_model": 32, "heads": 2, "layers": 1, "mlp_dim": 64,
                       "causal": True, "pool": "last"}, {"kind": "concat_ffn", "hidden": []}, 0.0),
    ("d16-l1-ft", {"d_model": 16, "heads": 2, "layers": 1, "mlp_dim": 32,
                   "tokenizer": "ft", "pool": "cls"}, {"kind": "concat_ffn", "hidden": []}, 0.0),
    ("d32-l1-speedcode-drop0.1", {"d_model": 32, "heads": 2, "layers": 1, "mlp_dim": 64,
                                  "speed_encoding": "code"}, None, 0.1),
    ("d32-l1-noweights", {"d_model": 32, "heads": 2, "layers": 1, "mlp_dim": 64}, None, 0.0),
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
    ap.add_argument("--features", help="comma-separated feature sets to run (default: all)")
    ap.add_argument("--init", help="a vitped-1 file per feature set to start from, as "
                    "FILE pattern with {features} (e.g. .cache/sweep/{features}-d32-l1-all.safetensors)")
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--out", default=os.path.join(HERE, ".cache", "sweep"))
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rows = []
    path = os.path.join(args.out, f"sweep-{args.subset}.csv")
    for kind in FEATURES:
        if args.features and kind not in args.features.split(","):
            continue
        for tag, over, fusion, dropout in VARIANTS:
            if kind == "bbox-only" and "speed" in tag:
                continue
            if args.variants and tag not in args.variants.split(","):
                continue
            name = f"{kind}-{tag}-{args.subset}"
            if args.init:
                name += f"-from-all-lr{args.lr:g}"
            elif args.lr != 3e-4:
                name += f"-lr{args.lr:g}"
            cfg_path = os.path.join(args.out, f"{name}.json")
            with open(cfg_path, "w") as f:
                json.dump(config(kind, over, fusion), f, indent=1)
            out = os.path.join(args.out, f"{name}.safetensors")
            cmd = [sys.executable, os.path.join(HERE, "train.py"), "--config", cfg_path,
                   "--jaad", args.jaad, "--subset", args.subset, "--out", out,
                   "--seed", str(args.seed), "--dropout", str(dropout), "--verbose", "0",
                   "--lr", str(args.lr)]
            if tag.endswith("noweights"):
                cmd += ["--class-weights", "none"]
            if args.init:
                cmd += ["--init", args.init.format(features=kind, tag=tag)]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode:
                print(r.stderr[-2000:], file=sys.stderr)
                continue
            rec = json.loads(r.stdout.strip().splitlines()[-1])
            row = {"variant": name, "features": "+".join(FEATURES[kind][0]), "epochs": rec["epochs_run"],
                   "val_loss": rec["val_loss"], **rec["val"]}
            rows.append(row)
            print(" ".join(f"{k}={v}" for k, v in row.items()), flush=True)
            # One row at a time, so that an interrupted sweep keeps what it ran.
            new = not os.path.exists(path)
            with open(path, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(row))
                if new:
                    w.writeheader()
                w.writerow(row)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
