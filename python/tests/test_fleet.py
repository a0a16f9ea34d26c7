"""vitped.fleet on a local Ray with 2 CPUs over four inputs: the vtest
excerpt as a video, a copy with every second frame, one at half the size
(an actor's next video of another size), and a broken file.
The rows equal `vitped predict`'s on the same inputs, the broken file is in
the errors table, and a second run skips all three."""

import csv
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
FRAMES = ROOT / "tests/fixtures/vtest-excerpt/img1"
BIN = Path(os.environ.get("VITPED_BIN", ROOT / "target/release/vitped"))
PIXEL = ROOT / "weights/pixel-jaad_beh.safetensors"

from vitped import fleet  # noqa: E402


def need(module):
    """Ray and pyarrow are the fleet's: missing, the test fails saying so."""
    try:
        return __import__(module, fromlist=["_"])
    except ImportError as e:
        pytest.fail(f"{fleet.INSTALL} ({e})")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("drives")
    whole, half, small, broken = (d / n for n in ["excerpt.mp4", "excerpt-half.mp4", "excerpt-small.mp4", "broken.mp4"])
    enc = ["ffmpeg", "-v", "error", "-y", "-framerate", "10", "-i", str(FRAMES / "%06d.jpg"), "-pix_fmt", "yuv420p"]
    subprocess.run(enc + [str(whole)], check=True)
    subprocess.run(enc + ["-vf", "select=not(mod(n\\,2)),setpts=N/5/TB", "-r", "5", str(half)], check=True)
    subprocess.run(enc + ["-vf", "scale=384:288", str(small)], check=True)
    broken.write_bytes(b"\x00\x00\x00\x18ftypmp42" + os.urandom(4000))
    return [whole, half, small, broken]


def predicted(video, out):
    """`vitped predict`'s probabilities by (frame, track)."""
    subprocess.run(
        [str(BIN), "predict", "--backend", "cpu", "--video", str(video), "--weights", str(PIXEL),
         "--no-overlay", "--out", str(out)],
        check=True, capture_output=True,
    )
    with open(out / "predictions.csv") as f:
        return {(int(r["frame"]), r["track"]): float(r["probability"]) for r in csv.DictReader(f)}


def test_fleet_rows_equal_predict_and_a_rerun_skips(inputs, tmp_path):
    pq = need("pyarrow.parquet")
    need("ray")
    out = tmp_path / "results"
    # One actor takes every video in turn: each from a fresh state, the
    # small one on plans made again for its size.
    run = fleet.Fleet(videos=inputs, out=out, weights=str(PIXEL), workers=1, cpus=2)
    results = {Path(r.video).name: r for r in run.run(progress=None)}
    assert results["broken.mp4"].status == "failed" and results["broken.mp4"].error
    errors = pq.read_table(out / "errors").to_pydict()
    assert errors["video"] == [str(inputs[3])] and "broken.mp4" in errors["error"][0]
    # Each folder reads as one dataset, its types fixed.
    assert pq.read_table(out / "summaries").num_rows > 0 and pq.read_table(out / "rows").num_rows > 0
    for video in inputs[:3]:
        assert results[video.name].status == "done"
        rows = pq.read_table(out / "rows" / f"{fleet.key_of(video)}.parquet").to_pydict()
        got = {(f, t): p for f, t, p in zip(rows["frame"], rows["track"], rows["probability"]) if not np.isnan(p)}
        want = predicted(video, tmp_path / f"predict-{video.stem}")
        assert len(want) > 20 and set(got) == set(want), video
        assert max(abs(got[k] - want[k]) for k in want) <= 1e-5
        assert set(rows["orientation"]) <= {"", "front", "back", "left", "right"}
        summary = pq.read_table(out / "summaries" / f"{fleet.key_of(video)}.parquet").to_pydict()
        assert sum(summary["predictions"]) == len(want)
    again = fleet.Fleet(videos=inputs, out=out, weights=str(PIXEL), workers=2, cpus=2).run(progress=None)
    assert [r.status for r in again] == ["skipped"] * 4
    assert fleet.Fleet(videos=inputs, out=out, retry_failed=True).todo() == [inputs[3]]
    assert fleet.Fleet(videos=inputs, out=out, redo=True).todo() == inputs


def test_threads_share_the_cores():
    assert fleet.threads_per_worker(2, 2) == 1
    assert fleet.threads_per_worker(1, 2) == 2
    assert fleet.threads_per_worker(3, 8) == 2
    assert fleet.threads_per_worker(16, 2) == 1


def test_the_command_line_exits_with_the_failures(tmp_path):
    need("ray")
    bad = tmp_path / "missing.mp4"
    r = subprocess.run(
        [os.sys.executable, "-m", "vitped.fleet", "--videos", str(bad), str(FRAMES), "--out", str(tmp_path / "o"),
         "--cpus", "2", "--workers", "2"],
        capture_output=True, text=True,
    )
    assert r.returncode == 1, r.stderr
    assert "missing.mp4" in r.stdout and "failed" in r.stdout
    assert "img1" in r.stdout and " done " in r.stdout, r.stdout
