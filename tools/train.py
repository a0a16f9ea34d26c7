"""Trains a vitped-1 non-visual model on JAAD with the paper's recipe and
exports it for the engine.

Recipe: Adam (lr 3e-4), batch 32, binary cross-entropy with class weights
(negatives pos/total, positives neg/total), ReduceLROnPlateau (factor 0.2,
patience 5) and early stopping (patience 15, best weights kept) watching the
loss on JAAD's val split, at most 100 epochs. The test split is never read
here except, after training, to write the Keras-predictions fixture
(--fixture) that tests/keras_predictions.rs checks the engine against.

The sequences come from the engine itself (`vitped dataset --config`), so the
features Keras trains on are the ones `vitped eval` feeds the engine.

    KERAS_BACKEND=jax tools/.venv/bin/python tools/train.py \\
        --config weights/configs/bbox-only.json --jaad ../shared/jaad --subset all \\
        --out weights/bbox-only-jaad_all.safetensors --seed 0
"""

import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault("KERAS_BACKEND", "jax")

import jax
import keras
import numpy as np
from safetensors.numpy import load_file, save_file

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from vitped_keras import build, complete, export, load  # noqa: E402
from vitped_keras.config import members  # noqa: E402
from vitped_keras.load_weights import load_weights  # noqa: E402

FIXTURE_SAMPLES = 300


def sequences(vitped, config, jaad, subset, split, cache):
    """Inputs, labels of one split, made by `vitped dataset` (cached per config)."""
    os.makedirs(cache, exist_ok=True)
    tag = os.path.splitext(os.path.basename(config))[0]
    path = os.path.join(cache, f"{tag}-{subset}-{split}.safetensors")
    if not os.path.exists(path) or os.path.getmtime(path) < os.path.getmtime(config):
        subprocess.run([vitped, "dataset", "--jaad", jaad, "--subset", subset, "--split", split,
                        "--config", config, "--out", path], check=True)
    t = load_file(path)
    label = t.pop("label")
    t.pop("start_frame")
    return t, label


def write_fixture(model, x_test, path, weights, subset):
    """Keras's predictions on FIXTURE_SAMPLES evenly spaced test windows, with
    their inputs and indices: what tests/shipped.rs holds the engine to."""
    n = len(next(iter(x_test.values())))
    idx = np.linspace(0, n - 1, FIXTURE_SAMPLES).round().astype(np.int64)
    sub = {k: np.ascontiguousarray(v[idx]) for k, v in x_test.items()}
    p = model.predict(sub, batch_size=256, verbose=0).ravel().astype(np.float32)
    body = {f"input.{k}": v for k, v in sub.items()}
    body["probability"] = p
    body["index"] = idx.astype(np.float32)
    save_file(body, path, metadata={
        "weights": os.path.basename(weights), "subset": subset, "split": "test",
        "keras": keras.__version__, "jax": jax.__version__})
    print(f"wrote {path} ({FIXTURE_SAMPLES} test samples)")


def class_weights(y):
    pos = float(y.sum())
    total = float(len(y))
    return {0: pos / total, 1: (total - pos) / total}


def val_metrics(p, y):
    pred = p >= 0.5
    tp = float(np.sum(pred & (y == 1)))
    fp = float(np.sum(pred & (y == 0)))
    fn = float(np.sum(~pred & (y == 1)))
    acc = float(np.mean(pred == (y == 1)))
    prec = tp / (tp + fp) if tp + fp else 0.0
    rec = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * prec * rec / (prec + rec) if prec + rec else 0.0
    tnr = float(np.sum(~pred & (y == 0))) / max(1.0, float(np.sum(y == 0)))
    return {"accuracy": acc, "auc": roc_auc(p, y), "f1": f1, "precision": prec, "recall": rec,
            "balanced_accuracy": (rec + tnr) / 2}


def roc_auc(p, y):
    """Mann-Whitney U with ties counted half."""
    order = np.argsort(p, kind="stable")
    ranks = np.empty(len(p))
    sp = p[order]
    i = 0
    while i < len(p):
        j = i
        while j + 1 < len(p) and sp[j + 1] == sp[i]:
            j += 1
        ranks[order[i:j + 1]] = (i + j) / 2 + 1
        i = j + 1
    pos = y == 1
    npos, nneg = pos.sum(), (~pos).sum()
    if not npos or not nneg:
        return float("nan")
    return float((ranks[pos].sum() - npos * (npos + 1) / 2) / (npos * nneg))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, help="a vitped-1 config with non-visual streams only")
    ap.add_argument("--jaad", required=True, help="the JAAD folder")
    ap.add_argument("--subset", choices=["all", "beh"], default="all")
    ap.add_argument("--out", required=True, help="the vitped-1 file to write")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=100)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--dropout", type=float, default=0.0, help="training only (not in the file)")
    ap.add_argument("--vitped", default=os.path.join(HERE, "..", "target", "release", "vitped"),
                    help="the vitped binary (cargo build --release)")
    ap.add_argument("--cache", default=os.path.join(HERE, ".cache"), help="where the exported sequences go")
    ap.add_argument("--init", help="start from this vitped-1 file (same config), e.g. a jaad_all model for jaad_beh")
    ap.add_argument("--verbose", type=int, default=2, help="Keras fit verbosity (0 quiet, 2 one line per epoch)")
    ap.add_argument("--class-weights", choices=["balanced", "none"], default="balanced",
                    help="balanced: the paper's (negatives pos/total, positives neg/total)")
    ap.add_argument("--fixture", help="write Keras's predictions on test samples here (.safetensors)")
    args = ap.parse_args()

    cfg = load(args.config)
    for m in members(cfg):
        for s in m["streams"]:
            if s["kind"] != "nonvisual":
                sys.exit(f"{args.config}: stream `{s['name']}` is visual; JAAD's videos are not here")
    keras.utils.set_random_seed(args.seed)
    x_train, y_train = sequences(args.vitped, args.config, args.jaad, args.subset, "train", args.cache)
    x_val, y_val = sequences(args.vitped, args.config, args.jaad, args.subset, "val", args.cache)
    print(f"train {len(y_train)} ({int(y_train.sum())} positive), val {len(y_val)} ({int(y_val.sum())} positive)")

    model = build(cfg, dropout=args.dropout)
    if args.init:
        load_weights(model, args.init)
    model.compile(optimizer=keras.optimizers.Adam(args.lr), loss="binary_crossentropy",
                  metrics=["accuracy"])
    callbacks = [
        keras.callbacks.ReduceLROnPlateau(monitor="val_loss", factor=0.2, patience=5,
                                          verbose=min(1, args.verbose)),
        keras.callbacks.EarlyStopping(monitor="val_loss", patience=15, restore_best_weights=True,
                                      verbose=min(1, args.verbose)),
    ]
    t0 = time.time()
    hist = model.fit(x_train, y_train, batch_size=args.batch, epochs=args.epochs,
                     validation_data=(x_val, y_val),
                     class_weight=class_weights(y_train) if args.class_weights == "balanced" else None,
                     callbacks=callbacks, shuffle=True, verbose=args.verbose)
    epochs_run = len(hist.history["loss"])
    best = int(np.argmin(hist.history["val_loss"]))
    p_val = model.predict(x_val, batch_size=256, verbose=0).ravel()
    vm = val_metrics(p_val, y_val)
    print(f"{epochs_run} epochs in {time.time() - t0:.0f} s; best val_loss {hist.history['val_loss'][best]:.4f} at epoch {best + 1}")
    print("val " + "  ".join(f"{k} {v:.3f}" for k, v in vm.items()))

    record = {
        "command": "tools/train.py " + " ".join(sys.argv[1:]),
        "seed": args.seed, "epochs_run": epochs_run, "best_epoch": best + 1,
        "val_loss": round(float(hist.history["val_loss"][best]), 5),
        "val": {k: round(v, 4) for k, v in vm.items()},
        "dropout": args.dropout, "class_weights": args.class_weights, "init": args.init and os.path.basename(args.init), "keras": keras.__version__, "jax": jax.__version__,
    }
    export(model, complete(json.loads(open(args.config).read())), args.out,
           extra_metadata={"vitped.trained": json.dumps(record)})
    print(f"wrote {args.out}")
    print(json.dumps(record))

    if args.fixture:
        x_test, _ = sequences(args.vitped, args.config, args.jaad, args.subset, "test", args.cache)
        write_fixture(model, x_test, args.fixture, args.out, args.subset)

if __name__ == "__main__":
    main()
