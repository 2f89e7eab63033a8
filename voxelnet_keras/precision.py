"""--precision fp32|bf16|fp16|auto -> a Keras dtype policy (float32 variables, low-precision math)."""
from .backend import tf
import keras

from kitti.hardware import cpu_precision, gpu_precision
from .config import DTYPE_POLICIES


def resolve_precision(name):
    """"auto" (kitti.hardware's rule): bf16 on a GPU that has it (compute capability 8.0 and up),
    fp16 with loss scaling on older GPUs (T4, V100); on a CPU bf16 where it computes bf16
    natively (AMX, AVX-512 BF16), else fp32."""
    if name != "auto":
        return name
    gpus = tf.config.list_physical_devices("GPU")
    if not gpus:
        return cpu_precision()
    capability = tf.config.experimental.get_device_details(gpus[0]).get("compute_capability") or (0, 0)
    return gpu_precision(tuple(capability) >= (8, 0))


def set_precision(name):
    """Set the global policy; returns the precision used (`auto` resolved)."""
    name = resolve_precision(name)
    keras.mixed_precision.set_dtype_policy(DTYPE_POLICIES[name])
    return name
