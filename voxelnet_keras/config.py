"""Configs are data: JSON files in configs/ (or any path), optionally based on another."""
import difflib
import json
from pathlib import Path

import numpy as np

from .config_keys import KEYS, added_after

CONFIG_DIR = Path(__file__).parent / "configs"
ROOT_CONFIG = CONFIG_DIR / "paper.json"      # every config is paper.json with some values changed
VERSION = 6                                  # paper.json's "version": raise it when a key is added or changes meaning
# The keys a run config of each older version lacks, with the value the code of that version used
# without them, so an old run infers as it trained (config_keys.KEYS' `added` and `before`).
ADDED_AFTER = added_after()


def _kind(value):
    """What a config value must stay when another config overrides it: a number (int or float),
    a flag, a string, a list or a section."""
    if isinstance(value, bool):
        return "true or false"
    if isinstance(value, (int, float)):
        return "a number"
    return {str: "a string", list: "a list", dict: "a section ({...})"}.get(type(value), type(value).__name__)


def _merge(base, override, where, prefix="", strict=True):
    """`override` on top of `base`; a key the base does not have is a mistake (a misspelt key
    would otherwise be ignored), named with the nearest valid one, and so is a value of another
    kind than the base's (null in the base takes any). `strict=False` takes keys the base lacks."""
    merged = dict(base)
    for key, value in override.items():
        if key not in base and not strict:
            merged[key] = value
            continue
        if key not in base:
            near = difflib.get_close_matches(key, list(base), n=1)
            hint = f"; did you mean '{prefix}{near[0]}'?" if near else f"; valid here: {', '.join(base)}"
            raise ValueError(f"{where}: unknown config key '{prefix}{key}'{hint}")
        if base[key] is not None and value is not None and _kind(value) != _kind(base[key]):
            raise ValueError(f"{where}: config key '{prefix}{key}' is {value!r}; expected {_kind(base[key])} "
                             f"(as in {base[key]!r})")
        nested = isinstance(value, dict) and isinstance(base[key], dict)
        merged[key] = _merge(base[key], value, where, f"{prefix}{key}.", strict) if nested else value
    return merged


def load_config(name_or_path):
    """A built-in config by name (`paper`, `small`, ...) or a JSON file; `base` names its parent."""
    path = Path(name_or_path)
    if not path.suffix:
        path = CONFIG_DIR / f"{name_or_path}.json"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in CONFIG_DIR.glob("*.json")))
        raise FileNotFoundError(f"no VoxelNet config {name_or_path!r} (built-in: {known}; or a path to a .json)")
    try:
        config = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON ({err})") from None
    if "base" in config:
        config = _merge(load_config(config.pop("base")), config, path)
    elif path != ROOT_CONFIG:
        config = upgrade(config, path)          # a whole config (a run's): upgraded, its keys and kinds checked
    check_ranges(config, path)
    check_extra_anchor_sizes(config, path)
    check_nearest_axis(config, path)
    check_paste_counts(config, path)
    return config


def _missing(reference, config, prefix=""):
    """Keys of `reference` that `config` lacks, dotted."""
    gaps = []
    for key, value in reference.items():
        if key not in config:
            gaps.append(prefix + key)
        elif isinstance(value, dict) and isinstance(config[key], dict):
            gaps += _missing(value, config[key], f"{prefix}{key}.")
    return gaps


def upgrade(config, where):
    """A whole config of this version as it is; one of an older version with the keys it lacks added
    as that code used them (ADDED_AFTER, version by version); anything else refused in one line."""
    version = config.get("version", 1)
    if version not in range(1, VERSION + 1):
        raise ValueError(f"{where}: config version {version!r}; this code reads versions 1 to {VERSION}")
    for older in range(version, VERSION):
        config = {**_merge(ADDED_AFTER[older], config, where, strict=False), "version": VERSION}
    root = json.loads(ROOT_CONFIG.read_text())
    gaps = _missing(root, config)
    if gaps:
        raise ValueError(f"{where}: a config of version {version} lacks {', '.join(gaps)}: not one this code "
                         "wrote; give a built-in config name or a config with \"base\"")
    _merge(root, config, where)                 # keys and kinds checked against paper.json
    return config


# (low, high) of the values that have a range (None: unbounded on that side), and the values with choices
RANGES = {key.keys: key.range for key in KEYS if key.range}
CHOICES = {key.keys: key.choices for key in KEYS if key.choices}


def check_ranges(config, where):
    """Every value with a range (RANGES) inside it, every value with choices (CHOICES) one of them."""
    def value(keys):
        section = config
        for key in keys:
            if not isinstance(section, dict) or key not in section:
                return None
            section = section[key]
        return section
    for keys, (low, high) in RANGES.items():
        v = value(keys)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and (v < low or (high is not None and v > high)):
            span = f"at least {low}" if high is None else f"in [{low}, {high}]"
            raise ValueError(f"{where}: config key '{'.'.join(keys)}' is {v}; must be {span}")
    for keys, options in CHOICES.items():
        v = value(keys)
        if v is not None and v not in options:
            raise ValueError(f"{where}: config key '{'.'.join(keys)}' is {v!r}; one of {', '.join(options)}")


def check_extra_anchor_sizes(config, where):
    """anchor.extra_sizes: a list of sections {"l", "w", "h", "z"} in metres, the first three above 0."""
    for i, size in enumerate(config["anchor"]["extra_sizes"]):
        numbers = isinstance(size, dict) and set(size) == {"l", "w", "h", "z"} and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in size.values())
        if not numbers or min(size["l"], size["w"], size["h"]) <= 0:
            raise ValueError(f"{where}: config key 'anchor.extra_sizes' item {i} is {size!r}; expected "
                             '{"l": length, "w": width, "h": height, "z": centre height}, metres, l, w, h above 0')


def check_nearest_axis(config, where):
    """targets.iou "nearest_axis" turns boxes to multiples of 90 degrees: the anchors must lie on them."""
    off_axis = [y for y in config["anchor"]["yaws_deg"] if y % 90]
    if config["targets"]["iou"] == "nearest_axis" and off_axis:
        raise ValueError(f"{where}: config key 'targets.iou' is 'nearest_axis', which matches boxes turned to the "
                         f"nearest multiple of 90 degrees, but 'anchor.yaws_deg' has {off_axis}; use anchors at "
                         "multiples of 90 degrees or 'rotated'")


def check_paste_counts(config, where):
    """augment.paste: how many objects of each class ground-truth sampling pastes, whole numbers from 0."""
    for name, count in config["augment"]["paste"].items():
        if not isinstance(count, int) or isinstance(count, bool) or count < 0:
            raise ValueError(f"{where}: config key 'augment.paste.{name}' is {count!r}; expected a whole number "
                             "of objects, 0 or more")


def weights_config(weights):
    """The config a run trained its weights with: config.json beside them, else `paper`."""
    beside = Path(weights).with_name("config.json")
    return str(beside) if beside.is_file() else "paper"


DTYPE_POLICIES = {"fp32": "float32", "bf16": "mixed_bfloat16", "fp16": "mixed_float16"}   # Keras policy names
PRECISIONS = (*DTYPE_POLICIES, "auto")     # --precision and train.precision; "auto" picks one per device


def training_precision(config, override=None):
    """The precision a run trains in: `override` (--precision), else the config's train.precision."""
    name = override or config["train"]["precision"]
    if name not in PRECISIONS:
        raise ValueError(f"config {config['name']!r}: train.precision {name!r} is not one of {', '.join(PRECISIONS)}")
    return name


def check_batchnorm(config):
    """Frozen BatchNorm epochs train the network for the moving averages: inference must use them."""
    if config["train"]["batchnorm_frozen_after_epoch"] is not None and config["inference"]["batchnorm"] != "moving":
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
