"""Scores the orientations a run wrote (OUT/context.csv) against the
labels read by eye in tests/fixtures/orientation/labels.csv (docs/POSE.md,
"Orientation, measured"): each label is matched to the run's box at its
frame that overlaps it most (IoU at least 0.5; none counts as wrong).

    vitped predict --video vtest.avi --out RUN [--pose-every N]
    python3 tools/score_context.py RUN/context.csv [RUN2/context.csv ...]

Prints, per run, the accuracy and each class's recall on every split.
Standard library only.
"""

import argparse
import csv
import os
from collections import defaultdict

LABELS = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "orientation", "labels.csv")
CLASSES = ("front", "back", "left", "right")


def iou(a, b):
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    if w <= 0 or h <= 0:
        return 0.0
    inter = w * h
    area = lambda r: (r[2] - r[0]) * (r[3] - r[1])
    return inter / (area(a) + area(b) - inter)


def score(path, labels):
    boxes = defaultdict(list)
    for r in csv.DictReader(open(path)):
        box = [float(r[k]) for k in ("x1", "y1", "x2", "y2")]
        boxes[int(r["frame"])].append((box, r["orientation"]))
    hits = defaultdict(lambda: defaultdict(lambda: [0, 0]))
    for lab in labels:
        box = [float(lab[k]) for k in ("x1", "y1", "x2", "y2")]
        cands = [(iou(box, b), o) for b, o in boxes.get(int(lab["frame"]), [])]
        best = max(cands, default=(0.0, ""))
        said = best[1] if best[0] >= 0.5 else ""
        for split in (lab["split"], "all"):
            for key in ("accuracy", lab["label"]):
                hits[split][key][0] += said == lab["label"]
                hits[split][key][1] += 1
    return hits


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="context.csv files")
    args = ap.parse_args()
    labels = list(csv.DictReader(open(LABELS)))
    for path in args.runs:
        hits = score(path, labels)
        print(path)
        for split in ("fit", "held-out", "fresh", "all"):
            h = hits[split]
            cells = [f"{k} {h[k][0] / max(h[k][1], 1):.3f} ({h[k][1]})" for k in ("accuracy",) + CLASSES]
            print(f"  {split:9} " + ", ".join(cells))


if __name__ == "__main__":
    main()
