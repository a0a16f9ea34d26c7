"""The paper's Ours 7: an ensemble of trained vitped-1 models (frozen) whose
probabilities a learned sigmoid combines, exported as one vitped-1 ensemble
file (MODEL.md, "Ensemble") that `vitped eval` runs like any model.

The combine layer, `sigmoid(w · p + b)` over the members' probabilities p, is
a logistic regression: it is fitted by Newton's method (exact, no learning
rate, no seed) on the members' predictions of the TRAIN split, with the same
class weights as tools/train.py, so that the val split stays unseen and the
ensemble's val numbers can be compared with the members'. (Fitting on val
would make them in-sample.)

Members' streams that share a name but not their features are renamed
`{name}_{i}` (and their tensors with them), so each reads its own input.

    KERAS_BACKEND=jax tools/.venv/bin/python tools/train_ensemble.py --jaad ../shared/jaad \\
        --subset all --members weights/a.safetensors weights/b.safetensors --out weights/ours7.safetensors
"""

import argparse
import json
import os
import sys

os.environ.setdefault("KERAS_BACKEND", "jax")

import jax
import keras
import numpy as np
from safetensors import safe_open

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from train import class_weights, sequences, val_metrics, write_fixture  # noqa: E402
from vitped_keras import build, complete  # noqa: E402
from vitped_keras.export import save  # noqa: E402
from vitped_keras.load_weights import load_weights  # noqa: E402


def read_member(path):
    with safe_open(path, "np") as f:
        meta = f.metadata()
        tensors = {k: f.get_tensor(k).astype(np.float32) for k in f.keys()}
    cfg = json.loads(meta["vitped.config"])
    if "ensemble" in cfg:
        sys.exit(f"{path}: an ensemble cannot be a member")
    return cfg, tensors


def assemble(paths):
    """The ensemble config and tensors (combine still to fit) of the members."""
    members, tensors, seen = [], {}, {}
    for i, path in enumerate(paths):
        cfg, t = read_member(path)
        cfg = complete(cfg)
        renames = {}
        for s in cfg["streams"]:
            if s["kind"] != "nonvisual":
                sys.exit(f"{path}: stream `{s['name']}` is visual; JAAD's videos are not here")
            key = json.dumps([s["features"], s["normalize"], s["speed_encoding"]])
            if s["name"] in seen and seen[s["name"]] != key:
                same = [n for n, k in seen.items() if k == key and n.startswith(s["name"] + "_")]
                renames[s["name"]] = same[0] if same else f"{s['name']}_{i}"
            seen.setdefault(renames.get(s["name"], s["name"]), key)
        for s in cfg["streams"]:
            s["name"] = renames.get(s["name"], s["name"])
        for k, v in t.items():
            for old, new in renames.items():
                if k.startswith(f"streams.{old}."):
                    k = f"streams.{new}." + k[len(f"streams.{old}."):]
            tensors[f"members.{i}.{k}"] = v
        cfg.pop("format", None)
        cfg.pop("name", None)
        members.append(cfg)
    return members, tensors


def member_probabilities(members, tensors, inputs):
    """[n, m]: each member's probability, by Keras, from its own weights."""
    cols = []
    tmp = os.path.join(HERE, ".cache", "member.safetensors")
    for i, m in enumerate(members):
        prefix = f"members.{i}."
        own = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
        cfg = {"format": "vitped-1", **m}
        save(tmp, own, cfg)
        model = build(cfg)
        load_weights(model, tmp)
        x = {s["name"]: inputs[s["name"]] for s in m["streams"]}
        cols.append(model.predict(x, batch_size=512, verbose=0).ravel())
    return np.stack(cols, axis=1).astype(np.float64)


def fit_logistic(p, y, weights, steps=50):
    """Weighted logistic regression of y on p by Newton's method (a tiny ridge
    keeps the Hessian invertible when members agree)."""
    x = np.concatenate([p, np.ones((len(p), 1))], axis=1)
    sw = np.where(y == 1, weights[1], weights[0])
    beta = np.zeros(x.shape[1])
    for _ in range(steps):
        q = 1 / (1 + np.exp(-(x @ beta)))
        grad = x.T @ (sw * (q - y)) + 1e-6 * beta
        hess = (x * (sw * q * (1 - q))[:, None]).T @ x + 1e-6 * np.eye(x.shape[1])
        step = np.linalg.solve(hess, grad)
        beta -= step
        if np.abs(step).max() < 1e-10:
            break
    return beta[:-1], beta[-1]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--members", nargs="+", required=True, help="trained vitped-1 files (two or more)")
    ap.add_argument("--jaad", required=True)
    ap.add_argument("--subset", choices=["all", "beh"], default="all")
    ap.add_argument("--out", required=True)
    ap.add_argument("--name", default="ours-7")
    ap.add_argument("--vitped", default=os.path.join(HERE, "..", "target", "release", "vitped"))
    ap.add_argument("--cache", default=os.path.join(HERE, ".cache"))
    ap.add_argument("--fixture", help="write Keras's predictions of the ensemble on test samples here")
    args = ap.parse_args()
    if len(args.members) < 2:
        sys.exit("an ensemble needs two members or more")

    members, tensors = assemble(args.members)
    cfg = {"format": "vitped-1", "name": args.name, "ensemble": members}
    cfg_path = os.path.join(args.cache, f"{os.path.splitext(os.path.basename(args.out))[0]}.json")
    os.makedirs(args.cache, exist_ok=True)
    with open(cfg_path, "w") as f:
        json.dump(cfg, f, indent=1)
    x_train, y_train = sequences(args.vitped, cfg_path, args.jaad, args.subset, "train", args.cache)
    x_val, y_val = sequences(args.vitped, cfg_path, args.jaad, args.subset, "val", args.cache)
    p_train = member_probabilities(members, tensors, x_train)
    w, b = fit_logistic(p_train, y_train.astype(np.float64), class_weights(y_train))
    tensors["ensemble.combine.weight"] = w.reshape(1, -1).astype(np.float32)
    tensors["ensemble.combine.bias"] = np.array([b], np.float32)

    p_val_members = member_probabilities(members, tensors, x_val)
    p_val = 1 / (1 + np.exp(-(p_val_members @ w + b)))
    vm = val_metrics(p_val.astype(np.float32), y_val)
    each = [val_metrics(p_val_members[:, i].astype(np.float32), y_val)["balanced_accuracy"]
            for i in range(len(members))]
    print("members' val balanced accuracy: " + ", ".join(f"{v:.3f}" for v in each))
    print("combine weight " + " ".join(f"{v:.3f}" for v in w) + f", bias {b:.3f}")
    print("ensemble val " + "  ".join(f"{k} {v:.3f}" for k, v in vm.items()))
    record = {
        "command": "tools/train_ensemble.py " + " ".join(sys.argv[1:]),
        "combine_fitted_on": "train", "members": [os.path.basename(m) for m in args.members],
        "members_val_balanced_accuracy": [round(v, 4) for v in each],
        "val": {k: round(v, 4) for k, v in vm.items()},
        "keras": keras.__version__, "jax": jax.__version__,
    }
    save(args.out, tensors, cfg, extra_metadata={"vitped.trained": json.dumps(record)})
    # The config beside the file too, as the shipped single models have it.
    with open(os.path.splitext(args.out)[0] + ".json", "w") as f:
        f.write(json.dumps(cfg, indent=2) + "\n")
    print(f"wrote {args.out} and its .json")
    print(json.dumps(record))

    if args.fixture:
        model = build(cfg)
        load_weights(model, args.out)
        x_test, _ = sequences(args.vitped, cfg_path, args.jaad, args.subset, "test", args.cache)
        write_fixture(model, x_test, args.fixture, args.out, args.subset)

if __name__ == "__main__":
    main()
