"""Configs are data: the `paper` config is config_keys' defaults; the others are JSON files in
configs/ (or any path) that name a `base` and change some values, or a run's whole config.json."""
import difflib
import json
from pathlib import Path

import numpy as np

from kitti.runs import in_run
from .config_keys import VERSION, added_after, paper_config, problems
from .runio import WEIGHTS_NAME

CONFIG_DIR = Path(__file__).parent / "configs"
PAPER = "paper"                              # the built-in config that is the table's defaults
# The keys a run config of each older version lacks, with the value the code of that version used
# without them, so an old run infers as it trained (config_keys.KEYS' `added` and `before`).
ADDED_AFTER = added_after()


def built_in():
    """The built-in configs' names."""
    return sorted([PAPER, *(p.stem for p in CONFIG_DIR.glob("*.json"))])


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


def _read_json(path):
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON ({err})") from None


def load_config(name_or_path):
    """A built-in config by name (`paper`, `small`, ...) or a JSON file; `base` names its parent.
    Every check of a config's values is here: keys and kinds (`_merge`), ranges, choices and rules
    (config_keys.problems)."""
    path = Path(name_or_path)
    if not path.suffix:
        path = CONFIG_DIR / f"{name_or_path}.json"
    if name_or_path == PAPER:
        config = paper_config()
    elif not path.is_file():
        raise FileNotFoundError(f"no VoxelNet config {name_or_path!r} (built-in: {', '.join(built_in())}; "
                                "or a path to a .json)")
    else:
        config = _read_json(path)
        if "base" in config:
            config = _merge(load_config(config.pop("base")), config, path)
        else:
            config = upgrade(config, path)          # a whole config (a run's): upgraded, its keys and kinds checked
    for key, problem in problems(config):
        raise ValueError(f"{path}: config key '{key}' is {problem}")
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
    root = paper_config()
    gaps = _missing(root, config)
    if gaps:
        raise ValueError(f"{where}: a config of version {version} lacks {', '.join(gaps)}: not one this code "
                         "wrote; give a built-in config name or a config with \"base\"")
    _merge(root, config, where)                 # keys and kinds checked against the defaults
    return config


def weights_config(weights):
    """The config a run trained its weights (a file or its run folder) with: config.json beside them, else `paper`."""
    beside = in_run(weights, WEIGHTS_NAME).with_name("config.json")
    return str(beside) if beside.is_file() else "paper"


DTYPE_POLICIES = {"fp32": "float32", "bf16": "mixed_bfloat16", "fp16": "mixed_float16"}   # Keras policy names
PRECISIONS = (*DTYPE_POLICIES, "auto")     # --precision and train.precision; "auto" picks one per device


def training_precision(config, override=None):
    """The precision a run trains in: `override` (--precision), else the config's train.precision."""
    return override or config["train"]["precision"]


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
