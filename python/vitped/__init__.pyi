"""Type stubs of the vitped package."""

from os import PathLike
from typing import List, Mapping, Optional, Tuple, Union

import numpy as np
import numpy.typing as npt

from ._vitped import (
    ArgumentError as ArgumentError,
    DeviceError as DeviceError,
    Detector as Detector,
    FileError as FileError,
    InputError as InputError,
    Model as Model,
    Pipeline as Pipeline,
    Session as Session,
    VitpedError as VitpedError,
    __version__ as __version__,
    plan_options as plan_options,
    read_frame as read_frame,
)

_Path = Union[str, PathLike[str]]

def predict_video(
    source: _Path,
    weights: Optional[_Path] = None,
    tracks: Optional[_Path] = None,
    out: Optional[_Path] = None,
    *,
    backend: str = "auto",
    stride: int = 1,
    max_tracks: int = 32,
    pose: bool = False,
    options: Optional[Mapping[str, object]] = None,
    as_array: bool = False,
) -> Union[List[Tuple[int, str, float]], npt.NDArray[np.void]]:
    """The library's pipeline over a video or a frame folder: its rows
    (frame, track, probability); `out` gets predictions.csv."""
