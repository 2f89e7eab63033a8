"""Run folders: the atomic write of the weights (CSV files go through kitti.io)."""
from kitti.io import write_atomic


def save_weights_atomic(model, path):
    """Keras writes the .weights.h5 beside the target, then it is renamed into place."""
    write_atomic(path, lambda tmp: model.save_weights(str(tmp)))
