"""Run folders: the weights' file name, and their atomic write (CSV files go through kitti.io)."""
from kitti.io import write_atomic

WEIGHTS_NAME = "voxelnet.weights.h5"           # what a training run writes in its folder (kitti.runs.in_run)


def save_weights_atomic(model, path):
    """Keras writes the .weights.h5 beside the target, then it is renamed into place."""
    write_atomic(path, lambda tmp: model.save_weights(str(tmp)))
