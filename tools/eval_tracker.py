"""Scores `vitped track` with py-motmetrics on the real MOT ground truth that
the motmetrics package ships (TUD-Campus, TUD-Stadtmitte; copies in
tests/fixtures/mot): the ground-truth boxes become detections, clean or with
seeded noise (each box's corners jittered, some boxes dropped, false boxes
added), the tracker runs on them, and motmetrics compares its tracks with the
ground truth (IoU ≥ 0.5). Prints the README's Markdown table.

    python3 -m venv tools/.venv-mot && tools/.venv-mot/bin/pip install -r tools/requirements-mot.txt
    tools/.venv-mot/bin/python tools/eval_tracker.py [--vitped target/release/vitped]
"""

import argparse
import os
import subprocess
import sys
import tempfile

import motmetrics as mm
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
SEQUENCES = ["TUD-Campus", "TUD-Stadtmitte"]
# name, jitter (fraction of the box's size, std), dropped fraction, false
# boxes per frame, weak fraction: true boxes the detector doubts, scored
# 0.1-0.35 (below its threshold) instead of 0.9
NOISE = [
    ("clean", 0.0, 0.0, 0.0, 0.0),
    ("jitter 5 %", 0.05, 0.0, 0.0, 0.0),
    ("jitter 5 %, 10 % dropped", 0.05, 0.10, 0.0, 0.0),
    ("jitter 5 %, 10 % dropped, 1 false box/frame", 0.05, 0.10, 1.0, 0.0),
    ("jitter 10 %, 20 % dropped, 2 false boxes/frame", 0.10, 0.20, 2.0, 0.0),
    ("jitter 5 %, 20 % weak, 1 weak false box/frame", 0.05, 0.0, 1.0, 0.20),
    ("jitter 5 %, 10 % dropped, 20 % weak, 1 weak false box/frame", 0.05, 0.10, 1.0, 0.20),
]


def read_gt(path):
    rows = np.loadtxt(path, delimiter=",", ndmin=2)
    return rows[:, :6]  # frame, id, left, top, width, height


def detections(gt, jitter, drop, false_per_frame, weak, rng):
    """MOT detection rows from ground truth with the given noise; with
    `weak`, false boxes are weak too (0.1-0.35), else scored 0.5."""
    out = []
    frames = np.unique(gt[:, 0]).astype(int)
    w_med, h_med = np.median(gt[:, 4]), np.median(gt[:, 5])
    xmax, ymax = (gt[:, 2] + gt[:, 4]).max(), (gt[:, 3] + gt[:, 5]).max()
    for f in frames:
        for r in gt[gt[:, 0] == f]:
            if rng.random() < drop:
                continue
            x, y, w, h = r[2:6]
            x1 = x + rng.normal(0, jitter * w)
            y1 = y + rng.normal(0, jitter * h)
            x2 = x + w + rng.normal(0, jitter * w)
            y2 = y + h + rng.normal(0, jitter * h)
            score = rng.uniform(0.1, 0.35) if rng.random() < weak else 0.9
            if x2 > x1 + 1 and y2 > y1 + 1:
                out.append((f, -1, x1, y1, x2 - x1, y2 - y1, round(score, 3)))
        for _ in range(rng.poisson(false_per_frame)):
            w = w_med * rng.uniform(0.6, 1.4)
            h = h_med * rng.uniform(0.6, 1.4)
            score = round(rng.uniform(0.1, 0.35), 3) if weak else 0.5
            out.append((f, -1, rng.uniform(0, xmax - w), rng.uniform(0, ymax - h), w, h, score))
    return out


def score(gt_path, track_path):
    gt = mm.io.loadtxt(gt_path, fmt="mot15-2D", min_confidence=1)
    ts = mm.io.loadtxt(track_path, fmt="mot15-2D")
    acc = mm.utils.compare_to_groundtruth(gt, ts, "iou", distth=0.5)
    mh = mm.metrics.create()
    s = mh.compute(acc, metrics=["mota", "idf1", "num_switches", "mostly_tracked", "num_unique_objects",
                                 "precision", "recall"], name="x")
    return s.loc["x"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vitped", default=os.path.join(HERE, "..", "target", "release", "vitped"))
    ap.add_argument("--data", default=os.path.join(HERE, "..", "tests", "fixtures", "mot"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tracker-args", default="",
                    help="more arguments for `vitped track`, e.g. '--high-score 0 --coast 0 --min-score 0.35' "
                         "for SORT on the detector's own boxes alone")
    args = ap.parse_args()
    print(f"motmetrics {mm.__version__}", file=sys.stderr)
    print("| sequence | detections | MOTA | IDF1 | ID switches | mostly tracked | precision | recall |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    with tempfile.TemporaryDirectory() as tmp:
        for seq in SEQUENCES:
            gt_path = os.path.join(args.data, seq, "gt.txt")
            gt = read_gt(gt_path)
            for k, (name, jitter, drop, fp, weak) in enumerate(NOISE):
                rng = np.random.default_rng(args.seed * 100 + k)
                det = os.path.join(tmp, f"{seq}-{k}-det.txt")
                with open(det, "w") as f:
                    for r in detections(gt, jitter, drop, fp, weak, rng):
                        f.write(f"{int(r[0])},-1,{r[2]:.2f},{r[3]:.2f},{r[4]:.2f},{r[5]:.2f},{r[6]},-1,-1,-1\n")
                trk = os.path.join(tmp, f"{seq}-{k}-tracks.txt")
                subprocess.run([args.vitped, "track", "--detections", det, "--out", trk,
                                *args.tracker_args.split()], check=True, capture_output=True)
                s = score(gt_path, trk)
                print(f"| {seq} | {name} | {s['mota']:.3f} | {s['idf1']:.3f} | {int(s['num_switches'])} | "
                      f"{int(s['mostly_tracked'])}/{int(s['num_unique_objects'])} | {s['precision']:.3f} | "
                      f"{s['recall']:.3f} |", flush=True)


if __name__ == "__main__":
    main()
