"""VoxelNet (Zhou & Tuzel 2018) in Keras 3 on TensorFlow, as the paper's detector (never imports torch).

`load_config` and `voxelize` are numpy-only; the model, training and prediction import
TensorFlow when they are used.
"""
from .config import load_config
from .voxelize import voxelize

__all__ = ["load_config", "voxelize"]
