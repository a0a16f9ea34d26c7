"""The Keras reference of the VIT-Ped family (vitped-1): build a Keras model
from a config, export a Keras model to a vitped-1 file, import models made
with the Keras ViViT example."""

from .build import build
from .config import complete, load
from .export import export, tensors
from .load_weights import load_weights

__all__ = ["build", "complete", "load", "export", "tensors", "load_weights"]
