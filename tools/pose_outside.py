"""How many of a run's poses lie on another body: the share of poses whose
seen keypoints (score >= 0.3) mostly fall outside their own box, and the
share of seen keypoints outside it, from a `vitped predict` run's
OUT/poses.csv and OUT/tracks.txt (docs/POSE.md, "Crops"). Standard library.

    python3 tools/pose_outside.py RUN
"""

import csv
import os
import sys

MIN_SCORE = 0.3


def main():
    run = sys.argv[1]
    boxes = {}
    for r in csv.reader(open(os.path.join(run, "tracks.txt"))):
        x, y, w, h = map(float, r[2:6])
        boxes[(r[0], r[1])] = (x, y, x + w, y + h)
    poses = {}
    for r in csv.DictReader(open(os.path.join(run, "poses.csv"))):
        if float(r["score"]) >= MIN_SCORE:
            poses.setdefault((r["frame"], r["track"]), []).append((float(r["x"]), float(r["y"])))
        else:
            poses.setdefault((r["frame"], r["track"]), [])
    mostly, seen, outside = 0, 0, 0
    for key, points in poses.items():
        x1, y1, x2, y2 = boxes[key]
        out = sum(1 for x, y in points if not (x1 <= x <= x2 and y1 <= y <= y2))
        seen, outside = seen + len(points), outside + out
        mostly += out * 2 > len(points)
    print(f"{len(poses)} poses: {mostly} ({100 * mostly / len(poses):.1f} %) with most seen keypoints "
          f"outside their box; {outside} of {seen} seen keypoints ({100 * outside / max(seen, 1):.1f} %) outside")


if __name__ == "__main__":
    main()
