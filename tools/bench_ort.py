"""The CPU peer benchmark against ONNX Runtime: each preset as one seeded
vitped-1 file (`vitped init`), exported to a standard ONNX graph with the
same weights (tools/onnx_export.py), checked against `vitped run` on the
same inputs (probabilities within 1e-4) before anything is timed, then
timed in interleaved rounds: ORT with its default threads, ORT with
intra-op threads set to the core count, and `vitped bench --backend cpu`;
then ORT with one intra-op thread against vitped on one rayon thread
(`RAYON_NUM_THREADS=1`: a one-core share of a vehicle's CPU). Both sides
are timed alike: at least 20 runs and --seconds after a warm-up, the
median with the run's min and 90th percentile. The best of the rounds is
kept for each side; prints a Markdown table.

    python3 -m venv tools/.venv-ort
    tools/.venv-ort/bin/pip install onnx onnxruntime numpy
    cargo build --release
    tools/.venv-ort/bin/python tools/bench_ort.py [--preset bbox-only] [--seconds 3] [--rounds 2]

`--detector` adds the person detector (tools/onnx_detector.py, its heads
checked against the TF.js fixture within 1e-3 first): frames/s at batch 1
and 4 at the median run, ORT's session runs over the 40 vtest frames
(decoded before) against `vitped bench --detector` (the network on frames
made before timing starts: the ratio). A last column gives the rate
`vitped detect --backend cpu --detect-batch B` prints after planning its
session over the same 40 JPEG files: decoding them and decoding the boxes
included, on the same two cores.
`--before OLD_VITPED` also times an older vitped binary in the same rounds
(a before/after table).
"""

import argparse
import glob
import json
import os
import platform
import re
import subprocess
import sys
import tempfile

import numpy as np
import onnxruntime as ort

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import onnx_detector  # noqa: E402
import onnx_export  # noqa: E402
from peer_inputs import MIN_RUNS, inputs_for, time_runs, timed, vitped_probabilities  # noqa: E402

BATCHES = {"spatiotemporal-224": [1, 4]}
DEFAULT_BATCHES = [1, 32]


def check(vitped, model, onnx_path, shapes):
    """The largest |ORT − vitped| over 8 random samples (vitped run, CPU)."""
    x = inputs_for(shapes, 8)
    want = vitped_probabilities(vitped, model, x)
    got = ort.InferenceSession(onnx_path, providers=["CPUExecutionProvider"]).run(None, x)[0]
    return float(np.max(np.abs(got - want)))


def ort_runner(onnx_path, threads):
    opts = ort.SessionOptions()
    if threads:
        opts.intra_op_num_threads = threads
    sess = ort.InferenceSession(onnx_path, opts, providers=["CPUExecutionProvider"])

    def run(shapes, batch, seconds):
        x = inputs_for(shapes, batch)
        return timed(batch, time_runs(lambda: sess.run(None, x), seconds))

    return run


def best_of(a, b):
    """The round with the higher rate (each keeps its own spread)."""
    return b if a is None or b["rate"] > a["rate"] else a


def vitped_bench(vitped, configs, preset, batch, seconds, threads=0):
    """`vitped bench` timed as ORT is (`threads` 1: one rayon thread)."""
    env = dict(os.environ, **({"RAYON_NUM_THREADS": str(threads)} if threads else {}))
    out = subprocess.run([vitped, "bench", "--configs", configs, "--preset", preset, "--batch", str(batch),
                          "--backend", "cpu", "--json", "--runs", str(MIN_RUNS), "--min-seconds", str(seconds)],
                         check=True, capture_output=True, text=True, env=env).stdout
    t = json.loads(out)[0]
    return {"rate": t["clips_per_s"], "ms_min": t["ms_min"], "ms_p90": t["ms_p90"]}


FRAMES = os.path.join(HERE, "..", "tests", "fixtures", "vtest-excerpt", "img1")


def detector_rows(binaries, seconds, rounds, cores):
    """Frames/s of the detector: ORT (both thread settings) and each vitped binary, interleaved."""
    cache = os.path.join(HERE, ".cache", "bench-ort", "nanodet-g-416-768x576.onnx")
    root = os.path.join(HERE, "..")
    onnx_detector.export(os.path.join(root, "weights", "nanodet-g-416.safetensors"), cache, (768, 576))
    cwd = os.getcwd()
    os.chdir(root)
    try:
        diff = onnx_detector.check(cache)
    finally:
        os.chdir(cwd)
    if diff > 1e-3:
        raise SystemExit(f"detector: ORT's heads differ from TF.js by {diff:.2e} (> 1e-3): not timed")
    frames = np.stack([onnx_detector.read_frame(p, 768, 576)
                       for p in sorted(glob.glob(os.path.join(FRAMES, "*.jpg")))])
    sessions = []
    for threads in (0, cores):
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
        sessions.append(ort.InferenceSession(cache, opts, providers=["CPUExecutionProvider"]))
    rows = []
    for batch in (1, 4):
        best = [0.0] * (2 + 2 * len(binaries))
        for _ in range(rounds):
            for i, sess in enumerate(sessions):
                best[i] = max(best[i], ort_frames_per_s(sess, frames, batch, seconds))
            for i, binary in enumerate(binaries):
                best[2 + 2 * i] = max(best[2 + 2 * i], vitped_detector_bench(binary, batch, seconds))
                best[3 + 2 * i] = max(best[3 + 2 * i], detect_rate(binary, batch))
        ort_best = max(best[0], best[1])
        rows.append({"preset": "nanodet-g-416", "batch": batch, "ort_default": best[0],
                     "ort_threads": best[1], "vitped_cpu": best[2], "vitped_detect": best[3],
                     "ratio": best[2] / ort_best, "max_abs_diff": diff,
                     **({"before_cpu": best[4], "before_detect": best[5]} if len(binaries) > 1 else {})})
    return rows


def ort_frames_per_s(sess, frames, batch, seconds):
    """Frames/s at the median run, as for the presets: `batch` frames a run,
    cycling through the decoded frames."""
    calls = [0]

    def run():
        k = calls[0] * batch % (len(frames) - batch + 1)
        calls[0] += 1
        sess.run(None, {"frames": frames[k:k + batch]})

    return timed(batch, time_runs(run, seconds))["rate"]


def vitped_detector_bench(vitped, batch, seconds):
    """Frames/s at the median run of `vitped bench --detector`: the network on
    frames made before timing starts, as ORT is timed."""
    det = os.path.join(HERE, "..", "weights", "nanodet-g-416.safetensors")
    r = subprocess.run([vitped, "bench", "--detector", det, "--frame-size", "768x576", "--batch", str(batch),
                        "--backend", "cpu", "--json", "--runs", str(MIN_RUNS), "--min-seconds", str(seconds)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{vitped} bench --detector failed (a build from before `bench --detector`?):\n{r.stderr}")
    return json.loads(r.stdout)[0]["clips_per_s"]


def detect_rate(vitped, batch):
    """The frames/s `vitped detect --backend cpu` prints over the vtest frames:
    its rate after planning where it prints one (ORT's session is made
    before its timing starts), else the whole run's."""
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run([vitped, "detect", "--frames", FRAMES, "--out", os.path.join(d, "d.txt"),
                            "--backend", "cpu", "--detect-batch", str(batch)],
                           check=True, capture_output=True, text=True)
    found = (re.search(r"; ([\d.]+) after planning", r.stdout + r.stderr)
             or re.search(r"\(([\d.]+) frames/s", r.stdout + r.stderr))
    if not found:
        raise SystemExit(f"vitped detect printed no rate:\n{r.stdout}{r.stderr}")
    return float(found.group(1))


def cell(t, fmt):
    """A rate with its runs' spread: `1,234.5 (0.81–0.97 ms)`."""
    return f"{format(t['rate'], f',{fmt}')} ({t['ms_min']:.2f}–{t['ms_p90']:.2f} ms)"


def print_row(r, fmt, diff):
    ort_best = max(r["ort_default"]["rate"], r["ort_threads"]["rate"])
    cells = [r["preset"], r["batch"], cell(r["ort_default"], fmt), cell(r["ort_threads"], fmt),
             cell(r["vitped_cpu"], fmt), f"{r['ratio']:.2f}×", cell(r["ort_1"], fmt), cell(r["vitped_1"], fmt),
             f"{r['vitped_1']['rate'] / r['ort_1']['rate']:.2f}×"]
    if "before_cpu" in r:
        cells += [cell(r["before_cpu"], fmt), f"{r['before_cpu']['rate'] / ort_best:.2f}×"]
    print("| " + " | ".join(str(c) for c in cells + [diff]) + " |", flush=True)


def print_detector_row(r):
    ort_best = max(r["ort_default"], r["ort_threads"])
    cells = ["nanodet-g-416", r["batch"]] + [f"{r[k]:.2f}" for k in ("ort_default", "ort_threads", "vitped_cpu")]
    cells += [f"{r['ratio']:.2f}×", f"{r['vitped_detect']:.2f}"]
    if "before_cpu" in r:
        cells += [f"{r['before_cpu']:.2f}", f"{r['before_cpu'] / ort_best:.2f}×", f"{r['before_detect']:.2f}"]
    print("| " + " | ".join(str(c) for c in cells + [f"{r['max_abs_diff']:.1e} (vs TF.js)"]) + " |", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", default=os.path.join(HERE, "..", "weights", "configs"))
    ap.add_argument("--preset", action="append", help="file stem in --configs (repeatable; default all)")
    ap.add_argument("--seconds", type=float, default=3.0, help="per side, round, preset and batch")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--vitped", default=os.path.join(HERE, "..", "target", "release", "vitped"))
    ap.add_argument("--json", help="also write the rows here")
    ap.add_argument("--detector", action="store_true", help="also time the person detector")
    ap.add_argument("--before", help="an older vitped binary to time in the same rounds (a before column)")
    args = ap.parse_args()
    binaries = [args.vitped] + ([args.before] if args.before else [])
    presets = args.preset or sorted(os.path.splitext(os.path.basename(p))[0]
                                    for p in glob.glob(os.path.join(args.configs, "*.json")))
    cache = os.path.join(HERE, ".cache", "bench-ort")
    os.makedirs(cache, exist_ok=True)
    cores = os.cpu_count()
    print(f"ONNX Runtime {ort.__version__}, {cores} CPUs, {platform.processor() or platform.machine()}",
          file=sys.stderr)
    before = " before clips/s | before / best ORT |" if args.before else ""
    print("| preset | batch | ORT default clips/s (run min–p90) | ORT {0} threads clips/s | vitped CPU clips/s | "
          "vitped / best ORT | ORT 1 thread | vitped 1 thread | 1 thread: vitped / ORT |{1} max abs diff |"
          .format(cores, before))
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |" + " --- | --- |" * bool(args.before) + " --- |")
    rows = []
    for preset in presets:
        model = os.path.join(cache, f"{preset}.safetensors")
        onnx_path = os.path.join(cache, f"{preset}.onnx")
        subprocess.run([args.vitped, "init", "--config", os.path.join(args.configs, f"{preset}.json"),
                        "--seed", "1", "--out", model], check=True, capture_output=True)
        shapes = onnx_export.export(model, onnx_path)
        diff = check(args.vitped, model, onnx_path, shapes)
        if diff > 1e-4:
            raise SystemExit(f"{preset}: ORT and vitped differ by {diff:.2e} (> 1e-4): not timed")
        runners = [ort_runner(onnx_path, 0), ort_runner(onnx_path, cores), ort_runner(onnx_path, 1)]
        for batch in BATCHES.get(preset, DEFAULT_BATCHES):
            best = [None] * (4 + len(binaries))
            for _ in range(args.rounds):
                for i, run in enumerate(runners):
                    best[i] = best_of(best[i], run(shapes, batch, args.seconds))
                for i, binary in enumerate(binaries):
                    best[4 + i] = best_of(best[4 + i], vitped_bench(binary, args.configs, preset, batch,
                                                                    args.seconds))
                best[3] = best_of(best[3], vitped_bench(args.vitped, args.configs, preset, batch,
                                                        args.seconds, threads=1))
            ort_best = max(best[0]["rate"], best[1]["rate"])
            rows.append({"preset": preset, "batch": batch, "ort_default": best[0], "ort_threads": best[1],
                         "ort_1": best[2], "vitped_1": best[3], "vitped_cpu": best[4],
                         "ratio": best[4]["rate"] / ort_best, "max_abs_diff": diff,
                         **({"before_cpu": best[5]} if args.before else {})})
            print_row(rows[-1], ".1f", f"{diff:.1e}")
    if args.detector:
        print("\n| detector | batch | ORT default frames/s | ORT {0} threads frames/s | vitped CPU frames/s | "
              "vitped / best ORT | vitped detect, JPEG files |{1} max abs diff |".format(
                  cores, " before frames/s | before / best ORT | before detect |" if args.before else ""))
        print("| --- | --- | --- | --- | --- | --- | --- |" + " --- | --- | --- |" * bool(args.before) + " --- |")
        for r in detector_rows(binaries, args.seconds, args.rounds, cores):
            rows.append(r)
            print_detector_row(r)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
