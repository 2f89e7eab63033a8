"""TensorFlow and Keras, imported once with TensorFlow's C++ start-up notices (oneDNN, CUDA
probing on machines without a GPU) kept off stderr, so command-line errors stay one line."""
import os
import sys

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")


def _import_quietly():
    sys.stderr.flush()
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        import tensorflow as tf
        import keras  # noqa: F401
        split = int(os.environ.get("VOXELNET_CPU_DEVICES", "0"))    # logical CPU devices (train --cpu-replicas)
        if split > 1:
            cpu = tf.config.list_physical_devices("CPU")[0]
            tf.config.set_logical_device_configuration(cpu, [tf.config.LogicalDeviceConfiguration()] * split)
        if "TF_CONFIG" not in os.environ:      # a multi-worker strategy must start the runtime itself
            tf.constant(0)                    # the first op starts the runtime and prints its notices
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return tf


tf = _import_quietly()
