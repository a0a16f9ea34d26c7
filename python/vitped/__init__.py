"""vitped: pedestrian crossing-intention models (VIT-Ped) on GPUs through
WGSL compute shaders, and on the CPU backend that computes the same ops.

The classes are thin wrappers of the Rust library (docs/BINDINGS.md):

>>> import numpy as np, vitped
>>> model = vitped.Model.shipped()              # or vitped.Model.load(path)
>>> model.inputs
{'bbox': (15, 4)}
>>> session = vitped.Session(model, backend="cpu", batch=32)
>>> p = session.predict({"bbox": np.zeros((3, 15, 4), np.float32)})
>>> p.shape, p.dtype
((3,), dtype('float32'))
"""

from __future__ import annotations

import csv
import os
from typing import Mapping, Optional, Union

import numpy as np

# Mesa's device-select Vulkan layer asks Wayland for a display and prints
# "XDG_RUNTIME_DIR is invalid" on a headless machine each time an adapter
# is looked for; vitped orders the adapters itself. Set before the native
# module loads, as the command line does at its start.
if "XDG_RUNTIME_DIR" not in os.environ:
    os.environ.setdefault("NODEVICE_SELECT", "1")

from ._vitped import (  # noqa: E402
    ArgumentError,
    DeviceError,
    Detector,
    FileError,
    InputError,
    Model,
    Pipeline,
    Session,
    VitpedError,
    __version__,
    plan_options,
    read_frame,
)
from ._vitped import predict_video as _predict_video

__all__ = [
    "ArgumentError",
    "DeviceError",
    "Detector",
    "FileError",
    "InputError",
    "Model",
    "Pipeline",
    "Session",
    "VitpedError",
    "plan_options",
    "predict_video",
    "read_frame",
    "__version__",
]

PathLike = Union[str, "os.PathLike[str]"]


def predict_video(
    source: PathLike,
    weights: Optional[PathLike] = None,
    tracks: Optional[PathLike] = None,
    out: Optional[PathLike] = None,
    *,
    backend: str = "auto",
    stride: int = 1,
    max_tracks: int = 32,
    pose: bool = False,
    options: Optional[Mapping[str, object]] = None,
    as_array: bool = False,
):
    """Predicts every tracked pedestrian's crossing over a video file or a
    folder of frames, with the library's pipeline (as ``vitped predict``).

    ``weights``: a model file (default: the shipped box model). ``tracks``:
    a track file (MOTChallenge, CSV or JAAD XML; default: the shipped
    detector and the tracker find the pedestrians). ``out``: a folder to
    write ``predictions.csv`` into (default: none is written). ``stride``:
    use every Nth frame. ``max_tracks``: tracks per model run. ``pose``: run
    the shipped pose estimator (on by itself for a model that reads poses).
    ``options``: plan options, as for ``Session`` (``plan_options()``).

    Returns the rows: a list of ``(frame, track, probability)`` tuples, or
    with ``as_array=True`` a NumPy structured array with fields ``frame``
    (int64), ``track`` (str) and ``probability`` (float32).
    """
    rows = _predict_video(
        os.fspath(source),
        None if weights is None else os.fspath(weights),
        None if tracks is None else os.fspath(tracks),
        backend,
        stride,
        max_tracks,
        pose,
        None if options is None else dict(options),
    )
    if out is not None:
        _write_predictions(os.fspath(out), rows)
    if not as_array:
        return rows
    width = max([len(t) for _, t, _ in rows], default=1)
    dtype = [("frame", np.int64), ("track", f"U{width}"), ("probability", np.float32)]
    return np.array(rows, dtype=dtype)


def _write_predictions(out: str, rows) -> None:
    """``out/predictions.csv`` as ``vitped predict`` writes it, replaced whole."""
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, "predictions.csv")
    part = path + ".part"
    with open(part, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "track", "probability"])
        for frame, track, p in rows:
            w.writerow([frame, track, np.format_float_positional(np.float32(p), trim="-")])
    os.replace(part, path)
