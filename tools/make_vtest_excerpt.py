"""Remakes tests/fixtures/vtest-excerpt from Debian's opencv-doc package.

- img1/000001.jpg ...: the first FRAMES frames of OpenCV's vtest.avi
  (pedestrians on a campus road, 768x576, 10 fps), as JPEG;
- tracks.txt: MOTChallenge tracks for them, made here by OpenCV's HOG person
  detector and a greedy IoU tracker. A STAND-IN until the engine's own
  detector and tracker exist; labelled so in the README;
- crops/: the reference visual inputs (docs/FORMAT.md, "Visual inputs") cut
  by OpenCV's own resize (INTER_LINEAR) from two frames stored losslessly as
  PNG, for boxes inside the frame and touching its edges, at 112 and 224;
  crops/cases.json lists them. tests/crops.rs holds the engine to them.

    apt-get install -y opencv-doc
    python3 -m venv /tmp/cv && /tmp/cv/bin/pip install -r tools/requirements-vision.txt
    /tmp/cv/bin/python tools/make_vtest_excerpt.py
"""
import json
import math
import os
import shutil

import cv2
import numpy as np

VIDEO = "/usr/share/doc/opencv-doc/examples/data/vtest.avi"
OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "fixtures", "vtest-excerpt")
FRAMES = 40
CROP_FRAMES = [1, 25]
SIZES = [112, 224]


def read_frames():
    cap = cv2.VideoCapture(VIDEO)
    frames = []
    while len(frames) < FRAMES:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    return frames


UPSCALE = 2  # vtest's pedestrians are 60-110 px tall; HOG's window is 128


def detect(frame, hog):
    big = cv2.resize(frame, None, fx=UPSCALE, fy=UPSCALE, interpolation=cv2.INTER_LINEAR)
    rects, weights = hog.detectMultiScale(big, winStride=(8, 8), padding=(8, 8), scale=1.05)
    u = UPSCALE
    boxes = [(x // u, y // u, (x + w) // u, (y + h) // u, float(s)) for (x, y, w, h), s in zip(rects, np.ravel(weights))]
    boxes = [b for b in boxes if b[4] > 0.3]
    boxes.sort(key=lambda b: -b[4])
    keep = []
    for b in boxes:
        if all(iou(b, k) < 0.4 for k in keep):
            keep.append(b)
    return keep


def iou(a, b):
    ix = max(0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def track(dets_per_frame, max_age=3, min_iou=0.3):
    """Greedy IoU matching, highest IoU first; tracks survive max_age misses."""
    tracks, next_id, rows = [], 1, []
    for f, dets in enumerate(dets_per_frame, start=1):
        pairs = sorted(((iou(t["box"], d), ti, di) for ti, t in enumerate(tracks) for di, d in enumerate(dets)), reverse=True)
        used_t, used_d = set(), set()
        for v, ti, di in pairs:
            if v < min_iou or ti in used_t or di in used_d:
                continue
            used_t.add(ti)
            used_d.add(di)
            tracks[ti].update(box=dets[di], age=0)
            rows.append((f, tracks[ti]["id"], dets[di]))
        for di, d in enumerate(dets):
            if di not in used_d:
                tracks.append({"id": next_id, "box": d, "age": 0})
                rows.append((f, next_id, d))
                next_id += 1
        for ti, t in enumerate(tracks):
            if ti not in used_t:
                t["age"] += 1
        tracks = [t for t in tracks if t["age"] <= max_age]
    return rows


# --- the visual inputs, written from docs/FORMAT.md on Python floats ---

def crop_box(b, W, H):
    x1, y1, x2, y2 = b
    c = 1.5 * min(x2 - x1, y2 - y1)
    x1 -= c // 2; y1 -= c // 2; x2 += c // 2; y2 += c // 2
    x1 = max(0, x1); y1 = max(0, y1); x2 = min(W - 1, x2); y2 = min(H - 1, y2)
    d = (y2 - y1) - (x2 - x1)
    x1 -= d / 2; x2 += d / 2
    if x1 < 0:
        x1 = 0
    if x2 > W:
        x1 -= x2 - W
        x2 = W
    x1 = max(0, x1)
    return [int(x1), int(y1), int(x2), int(y2)]


def pad_resize(crop, S):
    h, w = crop.shape[:2]
    k = S / max(w, h)
    nw, nh = int(math.floor(w * k)), int(math.floor(h * k))
    out = np.zeros((S, S, 3), np.uint8)
    if nw == 0 or nh == 0:
        return out
    r = cv2.resize(crop, (nw, nh), interpolation=cv2.INTER_LINEAR)
    ox, oy = (S - nw) // 2, (S - nh) // 2
    out[oy:oy + nh, ox:ox + nw] = r
    return out


def visual(frame_rgb, b, S, kind):
    H, W = frame_rgb.shape[:2]
    if kind == "global_context":
        return cv2.resize(frame_rgb, (S, S), interpolation=cv2.INTER_LINEAR)
    img = frame_rgb.copy()
    if kind == "local_surround":
        img[int(b[1]):int(b[3]), int(b[0]):int(b[2])] = 128
    x1, y1, x2, y2 = crop_box(list(b), W, H)
    return pad_resize(img[y1:y2, x1:x2], S)


def main():
    frames = read_frames()
    if os.path.isdir(OUT):
        shutil.rmtree(OUT)
    os.makedirs(os.path.join(OUT, "img1"))
    os.makedirs(os.path.join(OUT, "crops"))
    for i, f in enumerate(frames, start=1):
        cv2.imwrite(os.path.join(OUT, "img1", f"{i:06d}.jpg"), f, [cv2.IMWRITE_JPEG_QUALITY, 85])
    h, w = frames[0].shape[:2]
    with open(os.path.join(OUT, "seqinfo.ini"), "w") as ini:
        ini.write(f"[Sequence]\nname=vtest-excerpt\nimDir=img1\nframeRate=10\n"
                  f"seqLength={len(frames)}\nimWidth={w}\nimHeight={h}\nimExt=.jpg\n")
    hog = cv2.HOGDescriptor()
    hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
    rows = track([detect(f, hog) for f in frames])
    with open(os.path.join(OUT, "tracks.txt"), "w") as out:
        for f, tid, (x1, y1, x2, y2, s) in rows:
            out.write(f"{f},{tid},{x1},{y1},{x2 - x1},{y2 - y1},{s:.3f},-1,-1,-1\n")
    cases = []
    for fi in CROP_FRAMES:
        bgr = frames[fi - 1]
        png = f"frame{fi:06d}.png"
        cv2.imwrite(os.path.join(OUT, "crops", png), bgr)
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        dets = [r[2][:4] for r in rows if r[0] == fi]
        H, W = rgb.shape[:2]
        boxes = [list(map(float, dets[0])), [0.0, 3.5, 41.25, 120.0], [W - 37.5, H - 151.0, W - 1.0, H - 1.0]]
        for bi, b in enumerate(boxes):
            for S in SIZES:
                for kind in ["local_context", "local_surround", "global_context"]:
                    if kind == "global_context" and bi > 0:
                        continue
                    name = f"f{fi}_b{bi}_{kind}_{S}.png"
                    cv2.imwrite(os.path.join(OUT, "crops", name), cv2.cvtColor(visual(rgb, b, S, kind), cv2.COLOR_RGB2BGR))
                    cases.append({"frame": png, "box": b, "size": S, "input": kind, "file": name})
    with open(os.path.join(OUT, "crops", "cases.json"), "w") as out:
        json.dump({"opencv": cv2.__version__, "numpy": np.__version__, "cases": cases}, out, indent=1)
    print(f"{len(frames)} frames, {len(rows)} track rows, {len(set(r[1] for r in rows))} tracks, {len(cases)} crops")


if __name__ == "__main__":
    main()
