"""The paper's classifier: a fastai ResNet-101 on KITTI crops (never imports TensorFlow)."""
from .inference import Classifier

CLASSES = ("Car", "Van", "Truck", "Pedestrian", "Cyclist")      # the paper's five, what the classifier names

__all__ = ["Classifier", "CLASSES"]
