"""Configs are data: JSON files in configs/ (or any path), optionally based on another."""
import difflib
import json
from pathlib import Path

import numpy as np

CONFIG_DIR = Path(__file__).parent / "configs"


def _merge(base, override, where, prefix=""):
    """`override` on top of `base`; a key the base does not have is a mistake (a misspelt key
    would otherwise be ignored), named with the nearest valid one."""
    merged = dict(base)
    for key, value in override.items():
        if key not in base:
            near = difflib.get_close_matches(key, list(base), n=1)
            hint = f"; did you mean '{prefix}{near[0]}'?" if near else f"; valid here: {', '.join(base)}"
            raise ValueError(f"{where}: unknown config key '{prefix}{key}'{hint}")
        nested = isinstance(value, dict) and isinstance(base[key], dict)
        merged[key] = _merge(base[key], value, where, f"{prefix}{key}.") if nested else value
    return merged


def load_config(name_or_path):
    """A built-in config by name (`paper`, `small`, ...) or a JSON file; `base` names its parent."""
    path = Path(name_or_path)
    if not path.suffix:
        path = CONFIG_DIR / f"{name_or_path}.json"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in CONFIG_DIR.glob("*.json")))
        raise FileNotFoundError(f"no VoxelNet config {name_or_path!r} (built-in: {known}; or a path to a .json)")
    config = json.loads(path.read_text())
    if "base" in config:
        config = _merge(load_config(config.pop("base")), config, path)
    return config


DTYPE_POLICIES = {"fp32": "float32", "bf16": "mixed_bfloat16", "fp16": "mixed_float16"}   # Keras policy names
PRECISIONS = (*DTYPE_POLICIES, "auto")     # --precision and train.precision; "auto" picks one per device


def training_precision(config, override=None):
    """The precision a run trains in: `override` (--precision), else the config's train.precision
    (fp32 where a run config of older code lacks it)."""
    name = override or config["train"].get("precision", "fp32")
    if name not in PRECISIONS:
        raise ValueError(f"config {config['name']!r}: train.precision {name!r} is not one of {', '.join(PRECISIONS)}")
    return name


def check_batchnorm(config):
    """Frozen BatchNorm epochs train the network for the moving averages: inference must use them."""
    if config["train"].get("batchnorm_frozen_after_epoch") is not None and \
            config["inference"].get("batchnorm", "frame") != "moving":
        raise ValueError(f"config {config['name']!r}: train.batchnorm_frozen_after_epoch needs "
                         "inference.batchnorm 'moving' (the statistics the frozen epochs train for)")


def grid_shape(config):
    """(D, H, W) voxels along (z, y, x)."""
    r, v = config["point_range"], config["voxel_size"]
    return tuple(int(round((r[a][1] - r[a][0]) / v[a])) for a in ("z", "y", "x"))


def feature_shape(config):
    """(H, W) of the RPN's output maps: half the voxel grid (VoxelNet Fig. 4)."""
    _, h, w = grid_shape(config)
    return h // 2, w // 2


def range_min(config):
    return np.array([config["point_range"][a][0] for a in ("x", "y", "z")], dtype=np.float32)


def voxel_size(config):
    return np.array([config["voxel_size"][a] for a in ("x", "y", "z")], dtype=np.float32)
