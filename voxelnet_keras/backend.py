"""TensorFlow and Keras, imported once, on first use of `tf`, with TensorFlow's C++ start-up notices
(oneDNN, CUDA probing on machines without a GPU) kept off stderr, so command-line errors stay one
line, and glibc's malloc set to reuse the freed memory of each step's tensors (kitti.memory).
`use_cpu_devices(n)` before that splits the CPU into n logical devices (train --cpu-replicas)."""
import os
import sys

from kitti.memory import keep_freed_memory

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")

_cpu_devices = 0


def use_cpu_devices(n):
    """Split the CPU into n logical devices when TensorFlow starts (MirroredStrategy over them)."""
    global _cpu_devices
    if "tf" in globals():
        raise RuntimeError("the CPU must be split before TensorFlow starts: run --cpu-replicas as its own command")
    _cpu_devices = n


def _import_quietly():
    keep_freed_memory()
    sys.stderr.flush()
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        import tensorflow as tf
        import keras  # noqa: F401
        if _cpu_devices > 1:
            cpu = tf.config.list_physical_devices("CPU")[0]
            tf.config.set_logical_device_configuration(cpu, [tf.config.LogicalDeviceConfiguration()] * _cpu_devices)
        if "TF_CONFIG" not in os.environ:      # a multi-worker strategy must start the runtime itself
            tf.constant(0)                    # the first op starts the runtime and prints its notices
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return tf


def __getattr__(name):                        # `from .backend import tf` starts TensorFlow (PEP 562)
    if name == "tf":
        globals()["tf"] = _import_quietly()
        return globals()["tf"]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
