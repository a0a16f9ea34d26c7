"""The Python package against the command line it wraps: the same
probabilities as `vitped run`, the same boxes as `vitped detect`, the same
rows as `vitped predict`, and vitped's errors as exceptions.

Run from the repository root after `pip install ./python`:
    python -m pytest python/tests
VITPED_BIN names the `vitped` binary (default: target/release/vitped).
"""

import csv
import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vitped

ROOT = Path(__file__).resolve().parents[2]
JAAD = ROOT / "tests/fixtures/jaad-excerpt"
FRAMES = ROOT / "tests/fixtures/vtest-excerpt/img1"
BIN = Path(os.environ.get("VITPED_BIN", ROOT / "target/release/vitped"))
# The shipped intention models: each has its config beside it (the detector and
# the pose estimator are other formats).
MODELS = sorted(p for p in (ROOT / "weights").glob("*.safetensors") if p.with_suffix(".json").exists())


def vitped_cli(*args):
    assert BIN.exists(), f"{BIN} is missing: cargo build --release (or set VITPED_BIN)"
    r = subprocess.run([str(BIN), *map(str, args)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r.stdout


def read_safetensors(path):
    """The float32 tensors of a safetensors file (its format is 8 bytes of
    header length, a JSON header, then the data)."""
    raw = Path(path).read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    out = {}
    for name, t in header.items():
        if name == "__metadata__" or t["dtype"] != "F32":
            continue
        a, b = t["data_offsets"]
        out[name] = np.frombuffer(raw[8 + n + a : 8 + n + b], np.float32).reshape(t["shape"])
    return out


@pytest.mark.parametrize("weights", MODELS, ids=lambda p: p.stem)
def test_probabilities_equal_vitped_run(weights, tmp_path):
    subset = "beh" if "jaad_beh" in weights.name else "all"
    x = tmp_path / "x.safetensors"
    vitped_cli("dataset", "--jaad", JAAD, "--subset", subset, "--split", "test", "--weights", weights, "--out", x)
    want = np.array(vitped_cli("run", "--backend", "cpu", "--weights", weights, "--inputs", x).split(), np.float32)
    model = vitped.Model.load(weights)
    tensors = read_safetensors(x)
    inputs = {name: tensors[name] for name in model.inputs}
    got = vitped.Session(model, backend="cpu", batch=32).predict(inputs)
    assert got.dtype == np.float32 and got.shape == want.shape and len(want) > 20
    np.testing.assert_array_equal(got, want)


def test_any_batch_and_taps():
    model = vitped.Model.shipped()
    rng = np.random.default_rng(0)
    x = rng.normal(0, 20, (37, 15, 4)).astype(np.float32)
    whole = vitped.Session(model, backend="cpu", batch=37).predict({"bbox": x})
    session = vitped.Session(model, backend="cpu", batch=8, taps=["streams.bbox.pooled"])
    p, taps = session.predict_with_taps({"bbox": x})
    np.testing.assert_allclose(p, whole, atol=1e-6)
    assert taps["streams.bbox.pooled"].shape == (37, 32)
    # float64 and non-contiguous arrays are converted, not refused.
    wide = np.asfortranarray(x.astype(np.float64))
    np.testing.assert_allclose(session.predict({"bbox": wide}), p, atol=1e-6)


def test_model_config_and_inputs():
    model = vitped.Model.load(ROOT / "weights/context-jaad_beh.safetensors")
    assert isinstance(model.config, dict) and model.config["format"] == "vitped-1"
    assert all(isinstance(s, tuple) for s in model.inputs.values())
    assert model.parameters > 0


def detect_txt(path):
    boxes = {}
    for row in csv.reader(open(path)):
        f, _, x, y, w, h, s = map(float, row[:7])
        boxes.setdefault(int(f), []).append([x, y, w, h, s])
    return boxes


def test_detector_boxes_equal_vitped_detect(tmp_path):
    out = tmp_path / "d.txt"
    vitped_cli("detect", "--frames", FRAMES, "--out", out, "--backend", "cpu")
    want = detect_txt(out)
    detector = vitped.Detector.load(backend="cpu")
    frames = sorted(FRAMES.glob("*.jpg"))
    assert len(frames) == 40
    found = 0
    for k, path in enumerate(frames, start=1):
        got = detector.detect(vitped.read_frame(path))
        assert got.dtype == np.float32 and got.shape[1] == 5
        w = np.array(want.get(k, []), np.float64).reshape(-1, 5)
        assert got.shape[0] == w.shape[0], f"frame {k}"
        # The file holds left, top, width, height to 0.01 px, scores to 1e-4.
        mot = np.concatenate([got[:, :2], got[:, 2:4] - got[:, :2]], axis=1)
        np.testing.assert_allclose(mot, w[:, :4], atol=0.006)
        np.testing.assert_allclose(got[:, 4], w[:, 4], atol=6e-5)
        found += len(got)
    assert found > 100


def test_predict_video_equals_vitped_predict(tmp_path):
    cli_out = tmp_path / "cli"
    box = ROOT / "weights/bbox-only-jaad_all.safetensors"  # predict_video's default
    vitped_cli("predict", "--frames", FRAMES, "--weights", box, "--out", cli_out, "--backend", "cpu", "--no-overlay")
    with open(cli_out / "predictions.csv") as f:
        want = [(int(r["frame"]), r["track"], float(r["probability"])) for r in csv.DictReader(f)]
    rows = vitped.predict_video(FRAMES, backend="cpu")
    assert len(rows) == len(want) > 30
    for (f, t, p), (wf, wt, wp) in zip(rows, want):
        assert (f, t) == (wf, wt) and abs(p - wp) < 1e-4
    out = tmp_path / "py"
    arr = vitped.predict_video(FRAMES, out=out, backend="cpu", as_array=True)
    assert arr.dtype.names == ("frame", "track", "probability") and len(arr) == len(want)
    assert (out / "predictions.csv").read_text() == (cli_out / "predictions.csv").read_text()


def test_errors_are_exceptions_with_vitpeds_message(tmp_path):
    with pytest.raises(vitped.FileError, match="no/such.safetensors"):
        vitped.Model.load("no/such.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    with pytest.raises(vitped.FileError, match="bad.safetensors"):
        vitped.Model.load(bad)
    model = vitped.Model.shipped()
    with pytest.raises(vitped.ArgumentError, match="backend"):
        vitped.Session(model, backend="tpu")
    session = vitped.Session(model, backend="cpu")
    with pytest.raises(vitped.InputError, match=r"expected shape \[N, 15, 4\]"):
        session.predict({"bbox": np.zeros((2, 15, 3), np.float32)})
    x = np.zeros((3, 15, 4), np.float32)
    x[2, 4, 1] = np.nan
    with pytest.raises(vitped.InputError, match="sample 2"):
        session.predict({"bbox": x})
    with pytest.raises(vitped.InputError, match="missing"):
        session.predict({})
    with pytest.raises(vitped.InputError, match="not an input of this model"):
        session.predict({"bbox": x[:2], "pose": x[:2]})
    with pytest.raises(vitped.InputError, match="RGB"):
        vitped.Detector.load(backend="cpu").detect(np.zeros((8, 8, 4), np.uint8))
    with pytest.raises(vitped.VitpedError, match="nothing/here"):
        vitped.predict_video(tmp_path / "nothing/here", backend="cpu")
    with pytest.raises(vitped.ArgumentError, match="stride"):
        vitped.predict_video(FRAMES, backend="cpu", stride=0)
    with pytest.raises(vitped.ArgumentError, match="cpu_parts_per_thread"):
        vitped.Session(model, backend="cpu", options={"cpu_parts_per_thread": 0})
    with pytest.raises(vitped.ArgumentError, match="not an option"):
        vitped.Session(model, backend="cpu", options={"kernel": "tiled"})


def test_a_session_shared_by_threads_gives_each_its_own_answer():
    from concurrent.futures import ThreadPoolExecutor

    session = vitped.Session(vitped.Model.shipped(), backend="cpu", batch=4)
    rng = np.random.default_rng(1)
    xs = [rng.normal(0, 20, (9, 15, 4)).astype(np.float32) for _ in range(8)]
    alone = [session.predict({"bbox": x}) for x in xs]
    with ThreadPoolExecutor(4) as pool:
        together = list(pool.map(lambda x: session.predict({"bbox": x}), xs))
    for a, b in zip(alone, together):
        np.testing.assert_array_equal(a, b)


def test_every_plan_option_is_settable_and_the_reference_agrees():
    model = vitped.Model.shipped()
    x = np.random.default_rng(3).normal(0, 20, (5, 15, 4)).astype(np.float32)
    fast = vitped.Session(model, backend="cpu").predict({"bbox": x})
    given = {"kernels": "tiled", "conv": "direct", "gpu_timeout": 30, "cpu_parts_per_thread": 2}
    options = {}
    for name, accepts, _help in vitped.plan_options():
        options[name] = False if accepts == "true|false" else given[name]
    assert len(options) >= 11
    changed = vitped.Session(model, backend="cpu", options=options).predict({"bbox": x})
    np.testing.assert_allclose(changed, fast, atol=1e-5)
    reference = vitped.Session(model, backend="reference").predict({"bbox": x})
    np.testing.assert_allclose(reference, fast, atol=1e-5)


def test_pushing_frames_equals_vitped_predict(tmp_path):
    cli_out = tmp_path / "cli"
    pixel = ROOT / "weights/pixel-jaad_beh.safetensors"
    vitped_cli("predict", "--frames", FRAMES, "--weights", pixel, "--out", cli_out, "--backend", "cpu", "--no-overlay")
    with open(cli_out / "predictions.csv") as f:
        want = [(int(r["frame"]), r["track"], float(r["probability"])) for r in csv.DictReader(f)]
    pipeline = vitped.Pipeline(backend="cpu")  # the shipped pixel model, pose on by itself
    got, posed = [], 0
    for k, path in enumerate(sorted(FRAMES.glob("*.jpg")), start=1):
        for p in pipeline.push(vitped.read_frame(path), t=(k - 1) / 10):  # vtest: 10 fps
            assert set(p) == {"track", "box", "probability", "keypoints", "orientation", "orientation_from"}
            assert p["orientation_from"] in ("keypoints", "motion", "none")
            assert (p["orientation"] is None) == (p["orientation_from"] == "none")
            posed += p["keypoints"] is not None
            if p["probability"] is not None:
                got.append((k, p["track"], p["probability"]))
    assert len(got) == len(want) > 30 and posed > 100
    for (f, t, p), (wf, wt, wp) in zip(got, want):
        assert (f, t) == (wf, wt) and abs(p - wp) < 1e-5


def test_wrong_frames_are_input_errors_naming_dtype_and_shape():
    pipeline = vitped.Pipeline(backend="cpu")
    wrong = {
        "grey": np.zeros((16, 16), np.uint8),
        "float": np.zeros((16, 16, 3), np.float32),
        "complex": np.zeros((16, 16, 3), np.complex64),
        "four channels": np.zeros((16, 16, 4), np.uint8),
        "non-contiguous": np.zeros((16, 32, 3), np.uint8)[:, ::2],
    }
    for what, frame in wrong.items():
        with pytest.raises(vitped.InputError, match=r"dtype \w+, shape \(16, 16"):
            pipeline.push(frame)
    with pytest.raises(vitped.InputError, match="C-contiguous"):
        pipeline.push(wrong["non-contiguous"])
    assert pipeline.push(np.zeros((16, 16, 3), np.uint8)) == []


def test_auto_prints_no_adapter_noise_on_a_headless_machine():
    env = {k: v for k, v in os.environ.items() if k not in ("XDG_RUNTIME_DIR", "NODEVICE_SELECT")}
    code = "import vitped; vitped.Session(vitped.Model.shipped(), backend='auto')"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert "XDG_RUNTIME_DIR" not in r.stderr, r.stderr


def test_pixel_boxes_where_the_model_reads_deltas_warn_once():
    model = vitped.Model.shipped()
    rng = np.random.default_rng(1)
    # Boxes as a tracker gives them (pixels), not offsets from the first frame.
    raw = np.tile(np.array([600, 300, 660, 420], np.float32), (4, 15, 1)) + rng.normal(0, 3, (4, 15, 4)).astype(np.float32)
    session = vitped.Session(model, backend="cpu")
    with pytest.warns(UserWarning, match=r"`bbox` holds positions.*v_t − v_0"):
        session.predict({"bbox": raw})
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        session.predict({"bbox": raw})  # said once per session
        deltas = raw - raw[:, :1, :]
        vitped.Session(model, backend="cpu").predict({"bbox": deltas})
