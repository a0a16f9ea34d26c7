"""What the peer benchmarks (tools/bench_ort.py, tools/bench_jax.py) share:
seeded random inputs of a model's shapes, written as safetensors, and
vitped's own probabilities for them (`vitped run --backend cpu`), which
each peer is checked against before it is timed."""

import json
import os
import struct
import subprocess
import tempfile

import numpy as np


def write_safetensors(path, arrays):
    """float32 arrays as a safetensors file (8-byte header length, JSON, data)."""
    header, offset, blobs = {}, 0, []
    for name, a in arrays.items():
        b = np.ascontiguousarray(a, np.float32).tobytes()
        header[name] = {"dtype": "F32", "shape": list(a.shape), "data_offsets": [offset, offset + len(b)]}
        offset += len(b)
        blobs.append(b)
    h = json.dumps(header).encode()
    h += b" " * (-len(h) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(h)) + h + b"".join(blobs))


def inputs_for(shapes, batch, seed=0):
    """Uniform random inputs: `shapes` is [(name, per-sample shape)]."""
    rng = np.random.default_rng(seed)
    return {n: rng.random((batch, *s), np.float32) for n, s in shapes}


def vitped_probabilities(vitped, model, x):
    """`vitped run --backend cpu` of `model` on the inputs `x`."""
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "x.safetensors")
        write_safetensors(path, x)
        out = subprocess.run([vitped, "run", "--backend", "cpu", "--weights", model, "--inputs", path],
                             check=True, capture_output=True, text=True).stdout
    return np.array(out.split(), np.float32)


# Both sides of a peer benchmark are timed alike, as `vitped bench` times:
# at least MIN_RUNS timed runs and `seconds`, after a warm-up.
MIN_RUNS = 20


def time_runs(run, seconds, least=MIN_RUNS):
    """Seconds of each timed call of `run`, after one untimed."""
    import time
    run()
    times, start = [], time.perf_counter()
    while time.perf_counter() - start < seconds or len(times) < least:
        t = time.perf_counter()
        run()
        times.append(time.perf_counter() - t)
    return times


def timed(batch, seconds):
    """Samples/s at the median run, with the runs' min and p90 (ms)."""
    ms = np.sort(np.array(seconds) * 1e3)
    p90 = ms[min(len(ms), int(np.ceil(len(ms) * 0.9))) - 1]
    return {"rate": batch / float(np.median(ms)) * 1e3, "ms_min": float(ms[0]), "ms_p90": float(p90)}
