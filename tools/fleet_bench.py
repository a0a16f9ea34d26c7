#!/usr/bin/env python3
"""The fleet's threads rule, measured: 1 actor with 2 vitped threads
against 2 actors with 1 each, over four copies of the vtest excerpt (40
frames, 768x576, the shipped pixel model and pose), interleaved rounds on
one machine. Prints the seconds from the first video sent to the last
result (Ray's start apart) and the ratio.

    target/ci-venv/bin/python tools/fleet_bench.py [--rounds 3]
"""

import argparse
import platform
import shutil
import statistics
import subprocess
import tempfile
from pathlib import Path

from vitped import fleet

ROOT = Path(__file__).resolve().parents[1]


def cpu_name() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--rounds", type=int, default=3)
    a = p.parse_args()
    work = Path(tempfile.mkdtemp(prefix="vitped-fleet-bench-"))
    first = work / "drive0.mp4"
    subprocess.run(["ffmpeg", "-v", "error", "-framerate", "10", "-i",
                    str(ROOT / "tests/fixtures/vtest-excerpt/img1/%06d.jpg"), "-pix_fmt", "yuv420p", str(first)], check=True)
    videos = [first] + [shutil.copy(first, work / f"drive{i}.mp4") for i in range(1, 4)]
    videos = [Path(v) for v in videos]
    times = {1: [], 2: []}
    for r in range(a.rounds):
        for workers in (1, 2):
            out = work / f"out-{workers}-{r}"
            f = fleet.Fleet(videos=videos, out=out, workers=workers, cpus=2,
                            weights=str(ROOT / "weights/pixel-jaad_beh.safetensors"))
            f.run(progress=None)
            assert all(x.status == "done" for x in f.results), f.results
            times[workers].append(f.dispatch_seconds)
            print(f"round {r + 1}: {workers} actor(s) x {fleet.threads_per_worker(workers, 2)} thread(s): "
                  f"{f.dispatch_seconds:.2f} s ({160 / f.dispatch_seconds:.1f} frames/s)", flush=True)
    one, two = statistics.median(times[1]), statistics.median(times[2])
    print(f"\n{cpu_name()}, 2 cores; medians of {a.rounds} rounds (min-max):")
    print(f"| 1 actor x 2 threads | {one:.2f} s ({min(times[1]):.2f}-{max(times[1]):.2f}) | {160 / one:.1f} frames/s |")
    print(f"| 2 actors x 1 thread | {two:.2f} s ({min(times[2]):.2f}-{max(times[2]):.2f}) | {160 / two:.1f} frames/s |")
    print(f"2 actors x 1 thread / 1 actor x 2 threads, throughput: {one / two:.2f}x")
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
