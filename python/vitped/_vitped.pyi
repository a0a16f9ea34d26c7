"""Type stubs of vitped's compiled module (src/ of the Python package)."""

from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

class VitpedError(Exception):
    """Any vitped error; the message says what and where."""

class ArgumentError(VitpedError):
    """A value vitped cannot take (a backend name, a flag)."""

class FileError(VitpedError):
    """A file that cannot be read, or is not what it should be."""

class InputError(VitpedError):
    """Inputs of the wrong shape, non-finite values, no samples."""

class DeviceError(VitpedError):
    """No adapter, a lost device, a plan the device cannot hold."""

_Path = Union[str, PathLike[str]]

class Model:
    """A vitped-1 model: config plus tensors (docs/FORMAT.md)."""

    @staticmethod
    def load(path: _Path) -> Model:
        """Reads and checks a model file; FileError names what is wrong."""
    @staticmethod
    def shipped() -> Model:
        """The shipped box model (weights/bbox-only-jaad_all.safetensors)."""
    @property
    def config(self) -> Dict[str, Any]:
        """The model's config (docs/FORMAT.md)."""
    @property
    def inputs(self) -> Dict[str, Tuple[int, ...]]:
        """Each input's name and per-sample shape."""
    @property
    def parameters(self) -> int:
        """Parameters."""

class Session:
    """A model planned once on a backend, fed any number of samples."""

    def __init__(
        self,
        model: Model,
        backend: str = "auto",
        batch: int = 32,
        taps: Sequence[str] = ...,
        options: Optional[Dict[str, object]] = None,
    ) -> None: ...
    @property
    def backend(self) -> str:
        """"cpu" or "gpu: <adapter>"."""
    @property
    def batch(self) -> int:
        """Samples per run."""
    def predict(self, inputs: Dict[str, npt.ArrayLike]) -> npt.NDArray[np.float32]:
        """The crossing probability of every sample, shape (N,)."""
    def predict_with_taps(
        self, inputs: Dict[str, npt.ArrayLike]
    ) -> Tuple[npt.NDArray[np.float32], Dict[str, npt.NDArray[np.float32]]]:
        """(probabilities, {tap: (N, values)})."""

class Detector:
    """The person detector (NanoDet-g) on the engine's kernels."""

    @staticmethod
    def load(
        path: Optional[_Path] = None,
        backend: str = "auto",
        options: Optional[Dict[str, object]] = None,
    ) -> Detector:
        """A detector file, or the shipped NanoDet-g when path is None."""
    def detect(self, frame: npt.NDArray[np.uint8]) -> npt.NDArray[np.float32]:
        """People in an RGB frame (H, W, 3): (n, 5) rows x1, y1, x2, y2, score."""

def read_frame(path: _Path) -> npt.NDArray[np.uint8]:
    """An image file as RGB (H, W, 3), decoded as `vitped predict` decodes frames."""

class Pipeline:
    """The pipeline one frame at a time: detector, tracker, pose where the
    model needs it, and the model (default: the shipped pixel model)."""

    def __init__(
        self,
        model: Optional[Model] = None,
        backend: str = "auto",
        pose: Optional[bool] = None,
        stride: int = 1,
        max_tracks: int = 32,
        options: Optional[Dict[str, object]] = None,
    ) -> None: ...
    def push(self, frame: npt.NDArray[np.uint8], t: Optional[float] = None) -> List[Dict[str, Any]]:
        """One RGB frame (H, W, 3) uint8 taken at t seconds (None: when the
        call came; times must grow): a dict per tracked pedestrian with
        track, box, probability (None while its window fills), keypoints,
        orientation and orientation_from (keypoints, motion or none)."""
    def run(self, source: str, fps: Optional[float] = None) -> Dict[str, Any]:
        """A whole video or frame folder from a fresh state (plans kept):
        columns frame, track, x1, y1, x2, y2, orientation, probability (NaN
        while the window fills), a row per tracked pedestrian per frame,
        and frames, seconds."""

def predict_video(
    source: str,
    weights: Optional[str] = None,
    tracks: Optional[str] = None,
    backend: str = "auto",
    stride: int = 1,
    max_tracks: int = 32,
    pose: bool = False,
    options: Optional[Dict[str, object]] = None,
) -> List[Tuple[int, str, float]]: ...
def plan_options() -> List[Tuple[str, str, str]]:
    """Every plan option: (name, accepted values, help)."""
