"""Makes the frames and the crops of the labelled orientation set in
tests/fixtures/orientation (docs/POSE.md, "Orientation, measured").

    vitped predict --video VTEST --weights weights/pixel-jaad_beh.safetensors --out RUN
    python3 tools/make_orientation_set.py crops --tracks RUN/tracks.txt --crops DIR
    (label DIR/crops/*.png by eye into tests/fixtures/orientation/reads.csv: id,label,note)
    python3 tools/make_orientation_set.py merge --crops DIR

`crops` picks every STEP-th frame of vtest.avi (Debian's opencv-doc), writes
it to the fixture as JPEG (what the test reads), and cuts every tracked box
at least MIN_HEIGHT px tall, grown by GROW and enlarged SCALE times, to
DIR/crops/<id>.png for labelling, beside DIR/manifest.csv (the box and the
track's motion over its last MOTION_FRAMES frames, horizontal and vertical,
in box heights per frame).

`merge` writes tests/fixtures/orientation/labels.csv from the manifest and
the reads by eye, reads.csv beside it (label: front, back, left, right, or
ambiguous, left out).
A side-on read whose track moves clearly (|dx| >= MIN_MOTION) the other
way is looked at again, enlarged (a walker faces where they go, but a
track's box can drift onto a neighbour): REVIEWED holds the second look's
label; one not reviewed takes the motion's side. Both are printed.
A track whose id is a multiple of HELD_OUT_EVERY is held out (`split`
held-out), so no fitted rule sees a held-out person.

The fresh set (frames no threshold was fitted on) was made so:

    python3 tools/make_orientation_set.py crops --tracks RUN/tracks.txt --crops DIR --first 15 --step 20
    python3 tools/make_orientation_set.py merge --crops DIR --reads reads-fresh.csv --fresh

Needs ffmpeg; standard library otherwise.
"""

import argparse
import csv
import os
import subprocess
import tempfile

VIDEO = "/usr/share/doc/opencv-doc/examples/data/vtest.avi"
FIXTURE = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "orientation")
STEP = 10
MIN_HEIGHT = 60.0
GROW = 1.4
SCALE = 4
MOTION_FRAMES = 8
MIN_MOTION = 0.01
HELD_OUT_EVERY = 3
# Side-on reads that disagree with their track's motion, looked at again on
# the head enlarged 8x: the face is on the side read in each.
REVIEWED = {
    "f0320_t102": "right",  # standing, face and glasses to the right; box drifts left
    "f0620_t167": "right",  # face to the right; the track's box jumped from a neighbour
    "f0780_t218": "right",  # face to the right; the box slides onto a passer-by
}
WIDTH, HEIGHT = 768, 576
# Frames kept beside the labelled ones: 754 holds a pedestrian seen from
# behind whose crop MoveNet fills with the neighbour in front of her
# (tests/pose.rs, `keypoints_of_the_neighbour_are_dropped`).
EXTRA_FRAMES = [754]


def read_tracks(path):
    """{frame: [(track, x1, y1, x2, y2)]} from MOTChallenge rows."""
    out = {}
    for row in csv.reader(open(path)):
        f, t, x, y, w, h = int(row[0]), int(row[1]), *map(float, row[2:6])
        out.setdefault(f, []).append((t, x, y, x + w, y + h))
    return out


def motion(tracks, frame, track, height):
    """Mean centre step of `track` over its last MOTION_FRAMES frames up to
    `frame`, (dx, dy) in box heights per frame; (0, 0) when seen once."""
    seen = []
    for f in range(frame - MOTION_FRAMES + 1, frame + 1):
        for t, x1, y1, x2, y2 in tracks.get(f, []):
            if t == track:
                seen.append((f, (x1 + x2) / 2, (y1 + y2) / 2))
    if len(seen) < 2:
        return 0.0, 0.0
    (f0, x0, y0), (f1, x1, y1) = seen[0], seen[-1]
    n = (f1 - f0) * height
    return (x1 - x0) / n, (y1 - y0) / n


def extract(frames, tmp):
    """Writes tmp/NNNNNN.png for each 1-based frame, in one ffmpeg pass."""
    select = "+".join(f"eq(n\\,{f - 1})" for f in frames)
    subprocess.run(
        ["ffmpeg", "-v", "error", "-i", VIDEO, "-vf", f"select='{select}'",
         "-fps_mode", "passthrough", os.path.join(tmp, "%06d.png")],
        check=True)
    for k, f in enumerate(frames, 1):
        os.rename(os.path.join(tmp, f"{k:06d}.png"), os.path.join(tmp, f"f{f:06d}.png"))


def crops(args):
    tracks = read_tracks(args.tracks)
    labelled = [f for f in range(args.first, max(tracks) + 1, args.step) if f in tracks]
    frames = sorted(set(labelled + (EXTRA_FRAMES if args.first == STEP else [])))
    os.makedirs(os.path.join(args.crops, "crops"), exist_ok=True)
    os.makedirs(os.path.join(FIXTURE, "frames"), exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        extract(frames, tmp)
        for f in frames:
            png = os.path.join(tmp, f"f{f:06d}.png")
            subprocess.run(["ffmpeg", "-v", "error", "-y", "-i", png, "-q:v", "4",
                            os.path.join(FIXTURE, "frames", f"{f:06d}.jpg")], check=True)
            for t, x1, y1, x2, y2 in tracks[f] if f in labelled else []:
                if y2 - y1 < MIN_HEIGHT:
                    continue
                dx, dy = motion(tracks, f, t, y2 - y1)
                ident = f"f{f:04d}_t{t:03d}"
                cut(png, (x1, y1, x2, y2), os.path.join(args.crops, "crops", ident + ".png"))
                rows.append([ident, f, t, f"{x1:.1f}", f"{y1:.1f}", f"{x2:.1f}", f"{y2:.1f}",
                             f"{dx:.4f}", f"{dy:.4f}"])
    with open(os.path.join(args.crops, "manifest.csv"), "w", newline="") as out:
        w = csv.writer(out)
        w.writerow(["id", "frame", "track", "x1", "y1", "x2", "y2", "dx", "dy"])
        w.writerows(rows)
    print(f"{len(rows)} crops from {len(labelled)} frames: {args.crops}/crops")


def cut(png, box, out):
    x1, y1, x2, y2 = box
    cx, cy, w, h = (x1 + x2) / 2, (y1 + y2) / 2, (x2 - x1) * GROW, (y2 - y1) * GROW
    left, top = max(0, int(cx - w / 2)), max(0, int(cy - h / 2))
    right, bottom = min(WIDTH, int(cx + w / 2)), min(HEIGHT, int(cy + h / 2))
    crop = f"crop={right - left}:{bottom - top}:{left}:{top},scale=iw*{SCALE}:ih*{SCALE}:flags=lanczos"
    subprocess.run(["ffmpeg", "-v", "error", "-y", "-i", png, "-vf", crop, out], check=True)


def merge(args):
    manifest = {r["id"]: r for r in csv.DictReader(open(os.path.join(args.crops, "manifest.csv")))}
    reads = csv.DictReader(open(os.path.join(FIXTURE, args.reads)))
    labels = {r["id"]: r["label"].strip() for r in reads}
    rows, changed = [], 0
    for ident, label in sorted(labels.items()):
        if label == "ambiguous":
            continue
        if label not in ("front", "back", "left", "right"):
            raise SystemExit(f"{ident}: label {label!r} is not front, back, left, right or ambiguous")
        m = manifest[ident]
        dx = float(m["dx"])
        walked = "left" if dx < 0 else "right"
        if label in ("left", "right") and abs(dx) >= MIN_MOTION and walked != label:
            kept = REVIEWED.get(ident, walked)
            print(f"{ident}: read {label}, track moves {walked}: {kept}"
                  + (" (looked at again)" if ident in REVIEWED else ""))
            changed += kept != label
            label = kept
        split = "held-out" if int(m["track"]) % HELD_OUT_EVERY == 0 else "fit"
        split = "fresh" if args.fresh else split
        rows.append([m["frame"], m["track"], m["x1"], m["y1"], m["x2"], m["y2"],
                     m["dx"], m["dy"], label, split])
    path = os.path.join(FIXTURE, "labels.csv")
    if args.fresh:
        # Added to the labels fitted on, replacing an earlier fresh set.
        kept = [r for r in csv.reader(open(path))][1:]
        rows = [r for r in kept if r[9] != "fresh"] + rows
    with open(path, "w", newline="") as out:
        w = csv.writer(out)
        w.writerow(["frame", "track", "x1", "y1", "x2", "y2", "motion_x", "motion_y", "label", "split"])
        w.writerows(rows)
    counts = {c: sum(r[8] == c for r in rows) for c in ("front", "back", "left", "right")}
    print(f"{len(rows)} labels {counts}, {changed} side-on reads mirrored by motion")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("crops")
    c.add_argument("--tracks", required=True)
    c.add_argument("--crops", required=True)
    c.add_argument("--first", type=int, default=STEP, help="the first frame picked")
    c.add_argument("--step", type=int, default=STEP, help="frames between those picked")
    m = sub.add_parser("merge")
    m.add_argument("--crops", required=True)
    m.add_argument("--reads", default="reads.csv", help="the reads by eye, in the fixture")
    m.add_argument("--fresh", action="store_true",
                   help="labels of frames no rule was fitted on: split `fresh`, "
                        "added to labels.csv")
    args = ap.parse_args()
    crops(args) if args.cmd == "crops" else merge(args)


if __name__ == "__main__":
    main()
