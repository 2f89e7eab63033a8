"""The paper's classifier: a fastai ResNet-101 on KITTI crops (never imports TensorFlow)."""
from .inference import WEIGHTS_NAME, Classifier

CLASSES = ("Car", "Van", "Truck", "Pedestrian", "Cyclist")      # the paper's five, what the classifier names
ARCH_NAMES = ("resnet18", "resnet34", "resnet50", "resnet101")   # torchvision's ResNets (paper: resnet101)

__all__ = ["ARCH_NAMES", "Classifier", "CLASSES", "WEIGHTS_NAME"]
