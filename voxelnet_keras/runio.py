"""Run folders: the weights' file, checked, and its atomic write (CSV files go through kitti.io)."""
from kitti.io import write_atomic
from kitti.runs import in_run

WEIGHTS_NAME = "voxelnet.weights.h5"           # what a training run writes in its folder


def weights_file(path):
    """A .weights.h5 file, or the training run's folder that holds it -> the file, checked before
    TensorFlow loads: present, named as Keras 3 reads weights, HDF5 (FileNotFoundError, ValueError)."""
    weights = in_run(path, WEIGHTS_NAME)
    if not weights.is_file():
        raise FileNotFoundError(f"VoxelNet weights {weights} not found "
                                "(train them with `python -m voxelnet_keras.train ... --out RUN`)")
    if not weights.name.endswith(".weights.h5"):      # Keras 3 reads any other .h5 as a legacy whole model
        raise ValueError(f"VoxelNet weights {weights}: the file name must end in .weights.h5, as training "
                         "writes it (Keras 3 reads other names as another format); rename or link the file")
    import h5py
    if not h5py.is_hdf5(weights):
        raise ValueError(f"VoxelNet weights {weights}: cannot read the file (not HDF5: no HDF5 signature)")
    return weights


def save_weights_atomic(model, path):
    """Keras writes the .weights.h5 beside the target, then it is renamed into place."""
    write_atomic(path, lambda tmp: model.save_weights(str(tmp)))
