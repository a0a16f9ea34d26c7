"""Type stubs of the vitped package."""

from os import PathLike
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

from ._vitped import (
    ArgumentError as ArgumentError,
    DeviceError as DeviceError,
    Detector as Detector,
    FileError as FileError,
    InputError as InputError,
    Model as Model,
    Session as Session,
    VitpedError as VitpedError,
    __version__ as __version__,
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
    args: Sequence[str] = (),
    as_array: bool = False,
) -> Union[List[Tuple[int, str, float]], npt.NDArray[np.void]]:
    """Runs `vitped predict`; the rows of predictions.csv."""
