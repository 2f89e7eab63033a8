"""The paper's classifier: a fastai ResNet-101 on KITTI crops (never imports TensorFlow)."""
from .crops import CLASSES
from .inference import Classifier

__all__ = ["Classifier", "CLASSES"]
