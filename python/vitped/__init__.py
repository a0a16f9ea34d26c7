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

import os
from typing import Optional, Sequence, Union

import numpy as np

from ._vitped import (
    ArgumentError,
    DeviceError,
    Detector,
    FileError,
    InputError,
    Model,
    Session,
    VitpedError,
    __version__,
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
    "Session",
    "VitpedError",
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
    args: Sequence[str] = (),
    as_array: bool = False,
):
    """Runs ``vitped predict`` over a video file or a folder of frames.

    ``weights``: a model file (default: the shipped box model). ``tracks``:
    a track file (MOTChallenge, CSV or JAAD XML; default: the detector and
    tracker find the pedestrians). ``out``: a folder for predictions.csv,
    summary.csv and overlay frames (default: nothing is kept). ``args``:
    further ``vitped predict`` flags, e.g. ``["--stride", "2"]``.

    Returns the rows of predictions.csv: a list of ``(frame, track,
    probability)`` tuples, or with ``as_array=True`` a NumPy structured array
    with fields ``frame`` (int64), ``track`` (str) and ``probability``
    (float32).
    """
    rows = _predict_video(
        os.fspath(source),
        None if weights is None else os.fspath(weights),
        None if tracks is None else os.fspath(tracks),
        None if out is None else os.fspath(out),
        backend,
        list(args),
    )
    if not as_array:
        return rows
    width = max([len(t) for _, t, _ in rows], default=1)
    dtype = [("frame", np.int64), ("track", f"U{width}"), ("probability", np.float32)]
    return np.array(rows, dtype=dtype)
