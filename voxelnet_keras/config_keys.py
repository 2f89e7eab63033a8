"""Every VoxelNet config key once: what it means, its default (the paper's recipe: the `paper`
config is these defaults), its range or choices or rule, the config version it came in and what runs
of older versions meant by it. config.py's loading and checks, the upgrade of old run configs, the
"did you mean" hint and docs/config.md (`python -m voxelnet_keras.config_doc`) all read this table.

Adding a key: one row here (its `added` one above VERSION makes it the new version, its `before`
what older runs meant) and the code that uses it.
"""
import copy
from dataclasses import dataclass
from typing import Callable

NOT_GIVEN = object()


@dataclass(frozen=True)
class Key:
    path: str                      # dotted; a section's row covers the keys under it
    meaning: str
    default: object = NOT_GIVEN    # the `paper` config's value (NOT_GIVEN: base and version, set apart)
    range: tuple = None            # (low, high), None unbounded on that side
    choices: tuple = None          # the value, or each item of a list, one of these
    rule: Callable = None          # rule(value, config) -> what is wrong, or None
    added: int = 1                 # the config version it came in (1: the first)
    before: object = NOT_GIVEN     # what runs of older versions meant (their code's value), from `added`

    @property
    def keys(self):
        return tuple(self.path.split("."))


def _number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def anchor_sizes(sizes, config):
    for i, size in enumerate(sizes):
        if not (isinstance(size, dict) and set(size) == {"l", "w", "h", "z"} and all(map(_number, size.values()))
                and min(size["l"], size["w"], size["h"]) > 0):
            return (f"{size!r} at item {i}; expected {{\"l\": length, \"w\": width, \"h\": height, \"z\": centre "
                    "height}, metres, l, w, h above 0")


def anchors_on_the_axes(iou, config):
    off_axis = [y for y in config["anchor"]["yaws_deg"] if y % 90]
    if iou == "nearest_axis" and off_axis:
        return ("'nearest_axis', which matches boxes turned to the nearest multiple of 90 degrees, but "
                f"'anchor.yaws_deg' has {off_axis}; use anchors at multiples of 90 degrees or 'rotated'")


def whole_counts(counts, config):
    for name, count in counts.items():
        if not isinstance(count, int) or isinstance(count, bool) or count < 0:
            return f"{count!r} for {name}; expected a whole number of objects, 0 or more"


def moving_statistics_at_inference(epoch, config):
    """Frozen BatchNorm epochs train the network for the moving averages: inference must use them."""
    if epoch is not None and config["inference"]["batchnorm"] != "moving":
        return f"{epoch}, which needs inference.batchnorm 'moving' (the statistics the frozen epochs train for)"


KEYS = (
    Key("base", "a config file only: the built-in config (or file) it changes; the resolved config has no `base`"),
    Key("name", "the config's name, as runs and results record it", default="paper"),
    Key("description", "one sentence: what the config is for",
        default="The paper's recipe (VoxelNet 2.2, its gaps filled as docs/deviations.md lists): the 0.2 m grid, "
                "SGD 0.01 then 0.001, batch 16, eq. 1.8.",
        added=2, before=""),
    Key("version", "the config version the file was written for (older run configs are upgraded)"),
    Key("point_range", "metres of the LiDAR frame kept, per axis [low, high] (`x`, `y`, `z`): the voxel grid's extent",
        default={"x": [0.0, 70.4], "y": [-40.0, 40.0], "z": [-3.0, 1.0]}),
    Key("voxel_size", "metres of a voxel per axis (`x`, `y`, `z`)", default={"x": 0.2, "y": 0.2, "z": 0.4}),
    Key("max_points_per_voxel", "points kept per voxel, T (VoxelNet 2.1.1); the rest dropped at random", default=45,
        range=(1, None)),
    Key("voxel_offsets", "point features beside x, y, z, r: `mean` (offset from the voxel's point mean, the paper's), "
        "`centre` (from the voxel's centre)", default=["mean"], choices=("mean", "centre"), added=2, before=["mean"]),
    Key("min_points_per_voxel", "a voxel with fewer points is empty", default=1),
    Key("vfe_channels", "output channels of each VFE layer (eq. 2.1.1's stacked encoders)", default=[32, 128]),
    Key("middle_channels", "channels of the three 3D convolutions of the middle layers", default=[64, 64, 64]),
    Key("middle", "the middle layers: `dense` 3D convolutions, or `sparse` (the same convolutions on the columns that "
        "differ from the background; exact)", default="sparse", choices=("dense", "sparse"), added=2, before="sparse"),
    Key("rpn.blocks", "the RPN's three blocks as [channels, convolutions]", default=[[128, 4], [128, 6], [256, 6]]),
    Key("rpn.up_channels", "channels of each block's up-sampled map", default=256),
    Key("anchor.size", "the paper's anchor: length `l`, width `w`, height `h` in metres",
        default={"l": 3.5, "w": 1.5, "h": 1.7}),
    Key("anchor.z", "the anchor's centre height in the LiDAR frame, metres", default=-0.8),
    Key("anchor.yaws_deg", "anchor headings in degrees, at every feature-map cell", default=[0, 90]),
    Key("anchor.extra_sizes", "more anchor sizes beside `anchor.size`: a list of {l, w, h, z}, metres", default=[],
        rule=anchor_sizes, added=4, before=[]),
    Key("classes.positive", "label types the detector learns (class-agnostic: all one class)",
        default=["Car", "Van", "Truck", "Pedestrian", "Cyclist"]),
    Key("classes.ignored", "label types whose anchors are neither positive nor negative",
        default=["Misc", "Tram", "Person_sitting"]),
    Key("targets.positive_iou", "BEV IoU at or above which an anchor is positive", default=0.5, range=(0, 1)),
    Key("targets.negative_iou", "BEV IoU below which an anchor is negative", default=0.35, range=(0, 1)),
    Key("targets.best_anchor_tolerance", "IoUs this close to a box's best count as its best anchor too", default=1e-06),
    Key("targets.min_points_in_box", "a labelled box with fewer LiDAR points is ignored", default=1, added=2, before=0),
    Key("targets.inside_box_never_negative", "anchors whose centre lies in a labelled box are never negatives",
        default=False, added=2, before=False),
    Key("targets.iou", "matching IoU: `rotated` (box as labelled), `nearest_axis` (box turned to the anchors' nearest "
        "axis)", default="rotated", choices=("rotated", "nearest_axis"), rule=anchors_on_the_axes, added=5,
        before="rotated"),
    Key("loss.classification", "`eq_1_8` (the paper's normalised cross-entropy) or `focal` (sigmoid focal loss)",
        default="eq_1_8", choices=("eq_1_8", "focal"), added=2, before="eq_1_8"),
    Key("loss.alpha", "eq. 1.8's weight of the positives' term", default=1.5),
    Key("loss.beta", "eq. 1.8's weight of the negatives' term", default=1.0),
    Key("loss.focal_alpha", "the focal loss's weight of positives", default=0.25, range=(0, 1), added=2, before=0.25),
    Key("loss.focal_gamma", "the focal loss's focusing exponent", default=2.0, range=(0, None), added=2, before=2.0),
    Key("loss.smooth_l1_threshold", "where the regression loss's smooth-L1 turns from quadratic to linear",
        default=1.0),
    Key("augment.box_rotation", "each box turned by up to this many radians with its points (VoxelNet 3.1)",
        default=0.3141592653589793),
    Key("augment.box_translation_std", "each box moved by N(0, this) metres in x and y", default=1.0),
    Key("augment.global_scale", "the whole cloud scaled by U(low, high)", default=[0.95, 1.05]),
    Key("augment.global_rotation", "the whole cloud turned by up to this many radians", default=0.7853981633974483),
    Key("augment.flip_probability", "chance of a left-right flip of the cloud and boxes", default=0.0, range=(0, 1),
        added=2, before=0.0),
    Key("augment.paste", "objects of other training frames pasted in per class (ground-truth sampling), whole numbers "
        "from 0", default={"Car": 0, "Van": 0, "Truck": 0, "Pedestrian": 0, "Cyclist": 0}, rule=whole_counts, added=6,
        before={"Car": 0, "Van": 0, "Truck": 0, "Pedestrian": 0, "Cyclist": 0}),
    Key("augment.paste_min_points", "a training object needs this many points to enter the paste bank", default=5,
        range=(1, None), added=6, before=5),
    Key("train.optimizer", "`sgd` (the paper's, with `momentum`), `adam` or `adamw`", default="sgd",
        choices=("sgd", "adam", "adamw"), added=2, before="sgd"),
    Key("train.epochs", "epochs of a run", default=35, range=(1, None)),
    Key("train.batch_size", "frames per optimiser step (accumulated one frame at a time by default)", default=16,
        range=(1, None)),
    Key("train.learning_rate", "the rate until `lr_drop_epoch`", default=0.01, range=(0, None)),
    Key("train.lr_drop_epoch", "the epoch after which `learning_rate_after_drop` applies (stretched with --epochs)",
        default=30, range=(0, None)),
    Key("train.learning_rate_after_drop", "the rate after the drop", default=0.001, range=(0, None)),
    Key("train.momentum", "SGD's momentum", default=0.9, range=(0, 1)),
    Key("train.weight_decay", "AdamW's decoupled weight decay", default=0.0, range=(0, None), added=2, before=0.0),
    Key("train.clipnorm", "gradients clipped to this global norm", default=10.0, range=(0, None)),
    Key("train.batchnorm_frozen_after_epoch", "BatchNorm's statistics frozen after this epoch (null: never); needs "
        "`inference.batchnorm` moving", default=None, rule=moving_statistics_at_inference, added=2, before=None),
    Key("train.ema_decay", "decay of a moving average of the weights, validated and saved (null: none)", default=None,
        range=(0, 1), added=3, before=None),
    Key("train.precision", "`fp32`, `bf16`, `fp16` or `auto` (bf16 or fp16 where the device computes it)",
        default="auto", choices=("fp32", "bf16", "fp16", "auto"), added=2, before="fp32"),
    Key("inference.score_threshold", "boxes scored below it are dropped", default=0.994, range=(0, 1)),
    Key("inference.pre_nms_top_k", "the best-scored boxes kept before NMS", default=2000, range=(1, None)),
    Key("inference.nms_iou", "BEV IoU at which NMS suppresses a box", default=0.1, range=(0, 1)),
    Key("inference.merge_iou", "each kept box the score-weighted mean of those it suppresses at this BEV IoU (box "
        "voting; null: off)", default=0.7, range=(0, 1), added=2, before=None),
    Key("inference.max_detections", "boxes kept per frame after NMS", default=100, range=(1, None)),
    Key("inference.batchnorm", "`frame` (each frame's own statistics) or `moving` (the trained averages)",
        default="frame", choices=("frame", "moving"), added=2, before="frame"),

)

VERSION = max(k.added for k in KEYS)     # the newest key's version: what this code writes and reads


def nested(pairs):
    """{"a.b": v} -> {"a": {"b": v}}."""
    out = {}
    for path, value in pairs:
        *sections, last = path.split(".")
        node = out
        for s in sections:
            node = node.setdefault(s, {})
        node[last] = value
    return out


def added_after():
    """{older version: the keys its run configs lack, with the value its code used}, version by version."""
    versions = sorted({k.added for k in KEYS if k.added > 1})
    return {v - 1: nested((k.path, k.before) for k in KEYS if k.added == v) for v in versions}


def leaves(config, prefix=""):
    """Dotted paths of a config's values (sections walked into)."""
    for key, value in config.items():
        if isinstance(value, dict):
            yield from leaves(value, f"{prefix}{key}.")
        else:
            yield prefix + key


def row_of(path):
    """The table's row covering a dotted path (its own, or its section's), or None."""
    return next((k for k in KEYS if path == k.path or path.startswith(k.path + ".")), None)


def paper_config():
    """The `paper` config: every key's default, at this VERSION (a copy: callers may change it)."""
    return copy.deepcopy(nested((k.path, VERSION if k.path == "version" else k.default) for k in KEYS
                  if k.default is not NOT_GIVEN or k.path == "version"))


def value_at(config, keys):
    for key in keys:
        if not isinstance(config, dict) or key not in config:
            return NOT_GIVEN
        config = config[key]
    return config


def problems(config):
    """What is wrong with a resolved config's values, key by key: a range, the choices (of the value or
    of each item of a list), a row's rule. (Unknown keys and kinds are caught by config.py's merge.)"""
    for key in KEYS:
        v = value_at(config, key.keys)
        if v is NOT_GIVEN or v is None:
            continue
        low, high = key.range or (None, None)
        if key.range and _number(v) and (v < low or (high is not None and v > high)):
            yield key.path, f"{v}; must be " + (f"at least {low}" if high is None else f"in [{low}, {high}]")
        items = v if isinstance(v, list) else [v]
        if key.choices and any(item not in key.choices for item in items):
            yield key.path, f"{v!r}; {'each item ' if isinstance(v, list) else ''}one of {', '.join(key.choices)}"
        problem = key.rule(v, config) if key.rule else None
        if problem:
            yield key.path, problem
