"""--precision fp32|bf16|fp16 -> a Keras dtype policy (float32 variables, low-precision math)."""
from .backend import tf  # noqa: F401  (quiet TensorFlow start)
import keras

POLICIES = {"fp32": "float32", "bf16": "mixed_bfloat16", "fp16": "mixed_float16"}


def set_precision(name):
    keras.mixed_precision.set_dtype_policy(POLICIES[name])
