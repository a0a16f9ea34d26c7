"""vitped.fleet: a fleet's recordings through vitped on Ray.

One ``vitped.Pipeline`` per Ray actor (the model loaded and planned once
per actor, the plan options passed through), each video to one actor,
results as Parquet (docs/FLEET.md):

- ``OUT/rows/<video>.parquet``: a row per tracked pedestrian per frame:
  video, frame, track, x1, y1, x2, y2, orientation, probability (NaN while
  its window fills);
- ``OUT/summaries/<video>.parquet``: a row per track: when it was seen,
  when predicted on, its largest probability and its first frame predicted
  to cross;
- ``OUT/errors/<video>.parquet``: a video that failed (missing, corrupt,
  refused), with its error.

``pyarrow.dataset.dataset("OUT/rows")`` reads the rows of every video as
one dataset (and ``OUT/summaries``, ``OUT/errors`` likewise). A video with
rows or an error is done: a second run skips it, unless ``--redo`` (every
video) or ``--retry-failed`` (those with an error). Workers are sent paths,
never frames.

    python -m vitped.fleet --videos 'drives/*.mp4' --out results/ \\
        [--address local|auto|HOST:PORT] [--workers N] [--backend cpu|gpu]

The exit status is the number of videos that failed (at most 100).
"""

from __future__ import annotations

import argparse
import glob
import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import numpy as np

ROW_COLUMNS = ["video", "frame", "track", "x1", "y1", "x2", "y2", "orientation", "probability"]
SUMMARY_COLUMNS = [
    "video",
    "track",
    "first_seen_frame",
    "last_seen_frame",
    "first_predicted_frame",
    "last_predicted_frame",
    "predictions",
    "max_probability",
    "first_crossing_frame",
]
INSTALL = "the fleet needs Ray and pyarrow: pip install 'ray>=2.9' pyarrow"


def _need(module: str):
    try:
        return __import__(module)
    except ImportError as e:
        raise SystemExit(f"error: {INSTALL} ({e})") from None


def videos_of(patterns: Sequence[str]) -> List[Path]:
    """Every path the patterns name, globs expanded, in order, once each.
    A pattern that matches nothing is kept as given, so that it is
    reported as missing rather than silently dropped."""
    out: List[Path] = []
    for p in patterns:
        found = sorted(glob.glob(os.path.expanduser(p))) or [p]
        for f in found:
            path = Path(f)
            if path not in out:
                out.append(path)
    return out


def key_of(video: Path) -> str:
    """A file name for one video's results: its stem and a hash of its
    absolute path (two drives' ``front.mp4`` do not collide)."""
    digest = hashlib.sha1(str(video.resolve()).encode()).hexdigest()[:10]
    stem = "".join(c if c.isalnum() or c in "-_." else "_" for c in video.name)
    return f"{stem}-{digest}"


def threads_per_worker(workers: int, cpus: int) -> int:
    """vitped's CPU threads per actor: the cores shared out, at least one,
    so that N actors never run more threads than there are cores."""
    return max(1, cpus // max(1, workers))


def summarise(video: str, cols: Dict) -> Dict[str, list]:
    """Per-track summary columns of one video's rows."""
    frames = np.asarray(cols["frame"])
    probs = np.asarray(cols["probability"], dtype=np.float32)
    tracks = np.asarray(cols["track"], dtype=object)
    out: Dict[str, list] = {c: [] for c in SUMMARY_COLUMNS}
    for t in sorted(set(tracks.tolist()), key=lambda s: (len(s), s)):
        m = tracks == t
        f, p = frames[m], probs[m]
        done = ~np.isnan(p)
        crossing = f[done & (p >= 0.5)]
        out["video"].append(video)
        out["track"].append(t)
        out["first_seen_frame"].append(int(f.min()))
        out["last_seen_frame"].append(int(f.max()))
        out["first_predicted_frame"].append(int(f[done].min()) if done.any() else None)
        out["last_predicted_frame"].append(int(f[done].max()) if done.any() else None)
        out["predictions"].append(int(done.sum()))
        out["max_probability"].append(float(p[done].max()) if done.any() else None)
        out["first_crossing_frame"].append(int(crossing.min()) if len(crossing) else None)
    return out


def schemas():
    """The three tables' column types, fixed: a video where nobody crosses
    (all nulls) or nobody is seen (no rows) reads as one dataset with the
    others."""
    pa = _need("pyarrow")
    i64, f64, s = pa.int64(), pa.float64(), pa.string()
    rows = [("video", s), ("frame", i64), ("track", s), ("x1", f64), ("y1", f64),
            ("x2", f64), ("y2", f64), ("orientation", s), ("probability", pa.float32())]
    summary = [("video", s), ("track", s)] + [(c, i64) for c in SUMMARY_COLUMNS[2:7]]
    summary += [("max_probability", pa.float32()), ("first_crossing_frame", i64)]
    errors = [("video", s), ("error", s), ("seconds", f64)]
    return {k: pa.schema(v) for k, v in [("rows", rows), ("summaries", summary), ("errors", errors)]}


def _write_parquet(columns: Dict[str, list], path: Path, kind: str) -> None:
    """One Parquet file of table `kind`, written whole or not at all."""
    pa = _need("pyarrow")
    pq = __import__("pyarrow.parquet", fromlist=["parquet"])
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    pq.write_table(pa.table(columns, schema=schemas()[kind]), tmp)
    os.replace(tmp, path)


class Worker:
    """One actor's pipeline: the model loaded and planned once, each video
    run from a fresh state (``Pipeline.run``)."""

    def __init__(self, weights: Optional[str], backend: str, options: Optional[dict], pose: Optional[bool]):
        import vitped

        model = vitped.Model.load(weights) if weights else None
        self.pipeline = vitped.Pipeline(model, backend=backend, pose=pose, options=options)

    def run(self, video: str, fps: Optional[float]) -> dict:
        started = time.time()
        try:
            cols = self.pipeline.run(video, fps)
        except BaseException as e:  # a vitped panic too (PanicException): the video's, reported
            if isinstance(e, (KeyboardInterrupt, SystemExit)):
                raise
            return {"video": video, "error": f"{type(e).__name__}: {e}", "seconds": time.time() - started}
        return {"video": video, "cols": cols, "seconds": time.time() - started}


@dataclass
class Result:
    video: str
    frames: int = 0
    tracks: int = 0
    crossing: int = 0
    seconds: float = 0.0
    status: str = "done"
    error: str = ""


@dataclass
class Fleet:
    """What one fleet run is told."""

    videos: List[Path]
    out: Path
    weights: Optional[str] = None
    address: str = "local"
    workers: int = 1
    backend: str = "cpu"
    options: Optional[dict] = None
    pose: Optional[bool] = None
    fps: Optional[float] = None
    redo: bool = False
    retry_failed: bool = False
    gpus_per_worker: float = 1.0
    cpus: Optional[int] = None
    results: List[Result] = field(default_factory=list)
    #: Seconds from the first video sent to the last result (no Ray start).
    dispatch_seconds: float = 0.0

    def todo(self) -> List[Path]:
        """The videos to run: not done yet, or asked for again."""

        def done(v: Path) -> bool:
            name = f"{key_of(v)}.parquet"
            failed = (self.out / "errors" / name).exists()
            return (self.out / "rows" / name).exists() or (failed and not self.retry_failed)

        return [v for v in self.videos if self.redo or not done(v)]

    def run(self, progress=sys.stderr) -> List[Result]:
        """Runs every video not done yet; the results, skipped ones included."""
        ray = _need("ray")
        _need("pyarrow")
        todo = self.todo()
        self.results = [Result(str(v), status="skipped") for v in self.videos if v not in todo]
        if not todo:
            self.out.mkdir(parents=True, exist_ok=True)
            self._write_record()
            return self.results
        self._start(ray)
        try:
            actors = self._actors(ray)
            self._dispatch(ray, actors, todo, progress)
        finally:
            ray.shutdown()
        self._write_record()
        return self.results

    def _start(self, ray) -> None:
        if self.address == "local":
            ray.init(num_cpus=self.cpus or os.cpu_count(), include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=self.address, log_to_driver=False)

    def _actors(self, ray):
        cpus = int(ray.cluster_resources().get("CPU", 1))
        # An actor fits on one node: never more threads than its smallest has.
        nodes = [n["Resources"].get("CPU", 0) for n in ray.nodes() if n.get("Alive")]
        threads = min(threads_per_worker(self.workers, cpus), int(min(nodes, default=cpus)) or 1)
        resources = {"num_cpus": threads}
        if self.backend == "gpu":
            resources["num_gpus"] = self.gpus_per_worker
        env = {"env_vars": {"RAYON_NUM_THREADS": str(threads)}}
        self._remote = ray.remote(**resources)(Worker).options(runtime_env=env)
        return [self._new_actor() for _ in range(self.workers)]

    def _new_actor(self):
        return self._remote.remote(self.weights, self.backend, self.options, self.pose)

    def _dispatch(self, ray, actors, todo: List[Path], progress) -> None:
        queue = list(todo)
        running, sent = {}, {}
        for a in actors:
            if queue:
                v = queue.pop(0)
                ref = a.run.remote(str(v), self.fps)
                running[ref], sent[ref] = a, str(v)
        started, frames, finished = time.time(), 0, 0
        while running:
            [ref], _ = ray.wait(list(running), num_returns=1)
            actor = running.pop(ref)
            try:
                got = ray.get(ref)
            except Exception as e:  # the actor died (its model refused, out of memory): the video's error
                got = {"video": sent[ref], "error": f"{type(e).__name__}: {e}".strip(), "seconds": 0.0}
                actor = self._new_actor()
            if queue:
                v = queue.pop(0)
                nxt = actor.run.remote(str(v), self.fps)
                running[nxt], sent[nxt] = actor, str(v)
            r = self._record(got)
            frames += r.frames
            finished += 1
            self._progress(progress, finished, len(todo), frames, time.time() - started)
        self.dispatch_seconds = time.time() - started
        if progress is not None:
            progress.write("\n")

    def _record(self, got: dict) -> Result:
        video = got["video"]
        key = key_of(Path(video))
        errors = self.out / "errors" / f"{key}.parquet"
        if "error" in got:
            r = Result(video, seconds=got["seconds"], status="failed", error=got["error"])
            # No rows of an earlier run stay beside the error (a --redo that failed).
            for kind in ("rows", "summaries"):
                (self.out / kind / f"{key}.parquet").unlink(missing_ok=True)
            _write_parquet({"video": [video], "error": [r.error], "seconds": [r.seconds]}, errors, "errors")
        else:
            cols = got["cols"]
            n = len(cols["frame"])
            rows = {"video": [video] * n, **{c: cols[c] for c in ROW_COLUMNS[1:]}}
            summary = summarise(video, cols)
            errors.unlink(missing_ok=True)
            _write_parquet(summary, self.out / "summaries" / f"{key}.parquet", "summaries")
            _write_parquet(rows, self.out / "rows" / f"{key}.parquet", "rows")
            crossing = sum(f is not None for f in summary["first_crossing_frame"])
            r = Result(video, int(cols["frames"]), len(summary["track"]), crossing, got["seconds"])
        self.results.append(r)
        return r

    def _progress(self, out, done: int, total: int, frames: int, seconds: float) -> None:
        if out is None:
            return
        rate = frames / max(seconds, 1e-9)
        eta = seconds / done * (total - done)
        out.write(f"\r{done}/{total} videos, {frames} frames, {rate:.1f} frames/s, {eta:.0f} s left ")
        out.flush()

    def _write_record(self) -> None:
        failed = [r for r in self.results if r.status == "failed"]
        record = {
            "videos": len(self.videos),
            "done": sum(r.status == "done" for r in self.results),
            "skipped": sum(r.status == "skipped" for r in self.results),
            "failed": len(failed),
            "workers": self.workers,
            "backend": self.backend,
            "weights": self.weights,
        }
        (self.out / "fleet.json").write_text(json.dumps(record, indent=2) + "\n")


def table(results: List[Result]) -> str:
    """The final table, one line per video."""
    head = f"{'video':40} {'status':8} {'frames':>7} {'tracks':>6} {'crossing':>8} {'s':>7}"
    lines = [head]
    for r in results:
        name = r.video if len(r.video) <= 40 else "…" + r.video[-39:]
        lines.append(f"{name:40} {r.status:8} {r.frames:7} {r.tracks:6} {r.crossing:8} {r.seconds:7.1f}")
        if r.error:
            lines.append(f"    {r.error}")
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m vitped.fleet",
        description="Run vitped over many recorded videos on Ray, one pipeline per worker, "
        "results as Parquet (docs/FLEET.md).",
    )
    p.add_argument("--videos", nargs="+", required=True, help="videos or frame folders, globs allowed ('drives/*.mp4')")
    p.add_argument("--out", required=True, type=Path, help="results folder: rows/, summaries/, errors/ (Parquet, a file per video), fleet.json")
    p.add_argument("--weights", help="the model (default: the shipped pixel model, with pose)")
    p.add_argument("--address", default="local", help="local (a Ray of this machine's cores), auto (a running cluster) or HOST:PORT")
    p.add_argument("--workers", type=int, default=1, help="Ray actors, each with one pipeline (default 1)")
    p.add_argument("--backend", default="cpu", help="cpu, gpu or auto; gpu actors ask Ray for --gpus-per-worker GPUs")
    p.add_argument("--gpus-per-worker", type=float, default=1.0, help="GPUs each actor asks for with --backend gpu (a fraction shares one)")
    p.add_argument("--cpus", type=int, help="CPUs of a local Ray (default: all)")
    p.add_argument("--fps", type=float, help="the videos' frame rate (default: each video's own)")
    p.add_argument("--option", action="append", default=[], metavar="NAME=VALUE", help="a plan option (vitped.plan_options()), repeatable")
    p.add_argument("--redo", action="store_true", help="run every video again, those done included")
    p.add_argument("--retry-failed", action="store_true", help="run the videos that failed before again")
    a = p.parse_args(argv)
    if a.workers < 1:
        p.error("--workers must be at least 1")
    if any("=" not in o for o in a.option):
        p.error("--option takes NAME=VALUE (vitped.plan_options() lists the names)")
    options = dict(o.split("=", 1) for o in a.option) or None
    fleet = Fleet(
        videos=videos_of(a.videos),
        out=a.out,
        weights=a.weights,
        address=a.address,
        workers=a.workers,
        backend=a.backend,
        options=options,
        fps=a.fps,
        redo=a.redo,
        retry_failed=a.retry_failed,
        gpus_per_worker=a.gpus_per_worker,
        cpus=a.cpus,
    )
    results = fleet.run()
    print(table(results))
    failed = sum(r.status == "failed" for r in results)
    if failed:
        print(f"{failed} of {len(results)} videos failed: {a.out / 'errors'}", file=sys.stderr)
    return min(failed, 100)


if __name__ == "__main__":
    sys.exit(main())
