"""How well a pedestrian's image motion tells JAAD's `pose_left` from
`pose_right`: the motion cue of the orientation rule (docs/POSE.md,
"Orientation"). For every annotated frame of the train split whose
orientation is left or right, the box centre's mean horizontal step over the
last 8 frames, in box heights per frame, is compared with the label (left =
moving towards the image's left) at several thresholds; a frame whose motion
is under the threshold is not decided. Standard library only.

    python3 tools/check_orientation.py --jaad ../shared/jaad [--split train]
"""

import argparse
import os
import xml.etree.ElementTree as ET

FRAMES = 8
THRESHOLDS = [0.0, 0.005, 0.01, 0.02, 0.04]


def boxes(path):
    """{pedestrian id: {frame: (centre x, height)}} of one annotations file."""
    out = {}
    for track in ET.parse(path).getroot().iter("track"):
        for b in track.iter("box"):
            pid = next((a.text for a in b.iter("attribute") if a.get("name") == "id"), None)
            if pid is None:
                continue
            x = (float(b.get("xtl")) + float(b.get("xbr"))) / 2
            h = float(b.get("ybr")) - float(b.get("ytl"))
            out.setdefault(pid, {})[int(b.get("frame"))] = (x, h)
    return out


def sides(path):
    """[(pedestrian id, frame, 'left' | 'right')] of one appearance file."""
    out = []
    for track in ET.parse(path).getroot().iter("track"):
        for b in track.iter("box"):
            for side in ("left", "right"):
                if b.get(f"pose_{side}") == "1":
                    out.append((track.get("id"), int(b.get("frame")), side))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jaad", required=True)
    ap.add_argument("--split", default="train", choices=["train", "val", "test"])
    args = ap.parse_args()
    names = open(os.path.join(args.jaad, "split_ids", "default", f"{args.split}.txt")).read().split()
    right = {t: 0 for t in THRESHOLDS}
    decided = {t: 0 for t in THRESHOLDS}
    total = 0
    for name in names:
        app = os.path.join(args.jaad, "annotations_appearance", f"{name}_appearance.xml")
        if not os.path.exists(app):
            continue
        bx = boxes(os.path.join(args.jaad, "annotations", f"{name}.xml"))
        for pid, frame, side in sides(app):
            track = bx.get(pid, {})
            past = [track.get(f) for f in range(frame - FRAMES + 1, frame + 1)]
            if any(p is None for p in past):
                continue
            total += 1
            v = (past[-1][0] - past[0][0]) / (FRAMES - 1) / max(past[-1][1], 1.0)
            for t in THRESHOLDS:
                if abs(v) >= t and v != 0:
                    decided[t] += 1
                    right[t] += (v < 0) == (side == "left")
    print(f"{args.split}: {total} left/right frames with {FRAMES} frames of track")
    print("threshold  decided  agrees")
    for t in THRESHOLDS:
        d = decided[t]
        print(f"{t:9.3f}  {d / max(total, 1):7.1%}  {right[t] / max(d, 1):6.1%}")


if __name__ == "__main__":
    main()
