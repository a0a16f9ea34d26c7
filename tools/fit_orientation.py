"""Fits and scores the orientation rule's thresholds (FRONTAL_WIDTH,
PROFILE_NOSE, TURNED_NOSE in src/perception/orientation.rs) on the labelled
vtest.avi set (tests/fixtures/orientation), from the engine's own keypoints:

    cargo test --release --test orientation     # writes the keypoints
    python3 tools/fit_orientation.py target/tmp/orientation-keypoints.csv

Each threshold set is scored by accuracy; of the sets that tie for the
best, the median of each threshold is taken (the middle of the plateau,
not its edge). Reported: the rule before (shoulder width 0.10, no head
cue) on every label; the fixed held-out part (tracks whose id is a multiple
of 3) scored with thresholds fitted on the rest; a 3-fold cross-validation
by track id (each label scored once, by thresholds fitted without its
track); and the thresholds fitted on every label, which ship. Standard
library only. docs/POSE.md ("Orientation, measured") holds the output.
"""

import csv
import itertools
import statistics
import sys

CLASSES = ["front", "back", "left", "right"]
MIN_SCORE = 0.3
NOSE_OFFSET = 0.02
MIN_MOTION = 0.01
WIDTHS = [0.06, 0.08, 0.10, 0.12]
PROFILES = [round(0.03 + 0.005 * i, 3) for i in range(12)]
TURNS = [0.5, 0.6, 0.7, 0.8, 1.0, 99.0]


def read(path):
    out = []
    for r in csv.DictReader(open(path)):
        kp = [(float(r[f"x{k}"]), float(r[f"s{k}"])) for k in range(17)]
        out.append((int(r["track"]), CLASSES.index(r["label"]), kp, float(r["motion"])))
    return out


def rule(kp, motion, width, profile, turn):
    """src/perception/orientation.rs's `facing`, in box heights."""
    seen = lambda k: kp[k][1] >= MIN_SCORE
    pair = lambda a, b: (kp[a][0], kp[b][0]) if seen(a) and seen(b) else None
    torso = pair(5, 6) or pair(11, 12)
    nose = kp[0][0] if seen(0) else None
    ears = pair(3, 4)
    head = nose - (ears[0] + ears[1]) / 2 if ears and nose is not None else None
    prof = head if head is not None and abs(head) >= profile else None
    off = nose - (torso[0] + torso[1]) / 2 if torso and nose is not None else None
    side = lambda d: 2 if d < 0 else 3
    if torso:
        w = torso[0] - torso[1]
        turned = off is not None and abs(off) >= turn * abs(w)
        if abs(w) >= width and prof is None and not turned:
            return 0 if w > 0 else 1
    if prof is not None:
        return side(prof)
    if off is not None and abs(off) >= NOSE_OFFSET:
        return side(off)
    if abs(motion) >= MIN_MOTION:
        return side(motion)
    return (0 if torso[0] > torso[1] else 1) if torso else None


def before(kp, motion):
    """The rule before the head cue: shoulders 0.10 apart are frontal."""
    seen = lambda k: kp[k][1] >= MIN_SCORE
    pair = lambda a, b: (kp[a][0], kp[b][0]) if seen(a) and seen(b) else None
    torso = pair(5, 6) or pair(11, 12)
    if torso and abs(torso[0] - torso[1]) >= 0.10:
        return 0 if torso[0] > torso[1] else 1
    mid = torso or pair(3, 4)
    if mid and seen(0) and abs(kp[0][0] - (mid[0] + mid[1]) / 2) >= NOSE_OFFSET:
        return 2 if kp[0][0] < (mid[0] + mid[1]) / 2 else 3
    return (2 if motion < 0 else 3) if abs(motion) >= MIN_MOTION else None


def fit(rows):
    scored = []
    for t in itertools.product(WIDTHS, PROFILES, TURNS):
        right = sum(rule(kp, m, *t) == c for _, c, kp, m in rows)
        scored.append((right, t))
    best = max(s for s, _ in scored)
    ties = [t for s, t in scored if s == best]
    return tuple(statistics.median(t[i] for t in ties) for i in range(3))


def report(name, pairs):
    n = len(pairs)
    acc = sum(c == p for c, p in pairs) / n
    recall = []
    for k in range(4):
        of = [p for c, p in pairs if c == k]
        recall.append(f"{sum(p == k for p in of) / max(len(of), 1):.2f}")
    print(f"| {name} | {n} | {acc:.3f} | " + " | ".join(recall) + " |")


def main():
    rows = read(sys.argv[1] if len(sys.argv) > 1 else "target/tmp/orientation-keypoints.csv")
    print("| scored | labels | accuracy | front | back | left | right |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    report("rule before, every label", [(c, before(kp, m)) for _, c, kp, m in rows])
    folds, pairs = [], []
    for k in range(3):
        t = fit([r for r in rows if r[0] % 3 != k])
        test = [(c, rule(kp, m, *t)) for tr, c, kp, m in rows if tr % 3 == k]
        folds.append((k, t))
        pairs += test
        if k == 0:
            report(f"held-out part (fitted on the rest: {t})", test)
    report("3-fold by track, each label once", pairs)
    matrix = [[sum(1 for c, p in pairs if c == k and (p if p is not None else 4) == j) for j in range(5)]
              for k in range(4)]
    print("3-fold confusion (label: front, back, left, right, none):", matrix, file=sys.stderr)
    shipped = fit(rows)
    report(f"fitted on every label (ships: {shipped})", [(c, rule(kp, m, *shipped)) for _, c, kp, m in rows])
    print("folds' thresholds (width, profile, turn):", folds, file=sys.stderr)


if __name__ == "__main__":
    main()
