"""Every VoxelNet config key once: what it means, its range or choices, the config version it came in and
what runs of older versions meant by it. Defaults are paper.json's values; config.py's checks, the
upgrade of old run configs and docs/config.md (`python -m voxelnet_keras.config_doc`) all read this table.
"""
from dataclasses import dataclass

NOT_GIVEN = object()


@dataclass(frozen=True)
class Key:
    path: str                      # dotted; a section's row covers the keys under it
    meaning: str
    range: tuple = None            # (low, high), None unbounded on that side
    choices: tuple = None
    added: int = 1                 # the config version it came in (1: the first)
    before: object = NOT_GIVEN     # what runs of older versions meant (their code's value), from `added`

    @property
    def keys(self):
        return tuple(self.path.split("."))


KEYS = (
    Key("base", "a config file only: the built-in config (or file) it changes; the resolved config has no `base`"),
    Key("name", "the config's name, as runs and results record it"),
    Key("description", "one sentence: what the config is for", added=2, before=""),
    Key("version", "the config version the file was written for (older run configs are upgraded)"),
    Key("point_range", "metres of the LiDAR frame kept, per axis [low, high] (`x`, `y`, `z`): the voxel grid's extent"),
    Key("voxel_size", "metres of a voxel per axis (`x`, `y`, `z`)"),
    Key("max_points_per_voxel", "points kept per voxel, T (VoxelNet 2.1.1); the rest dropped at random", range=(1, None)),
    Key("voxel_offsets", "point features beside x, y, z, r: `mean` (offset from the voxel's point mean, the paper's), "
        "`centre` (from the voxel's centre)", added=2, before=["mean"]),
    Key("min_points_per_voxel", "a voxel with fewer points is empty"),
    Key("vfe_channels", "output channels of each VFE layer (eq. 2.1.1's stacked encoders)"),
    Key("middle_channels", "channels of the three 3D convolutions of the middle layers"),
    Key("middle", "the middle layers: `dense` 3D convolutions, or `sparse` (the same convolutions on the columns "
        "that differ from the background; exact)", choices=("dense", "sparse"), added=2, before="sparse"),
    Key("rpn.blocks", "the RPN's three blocks as [channels, convolutions]"),
    Key("rpn.up_channels", "channels of each block's up-sampled map"),
    Key("anchor.size", "the paper's anchor: length `l`, width `w`, height `h` in metres"),
    Key("anchor.z", "the anchor's centre height in the LiDAR frame, metres"),
    Key("anchor.yaws_deg", "anchor headings in degrees, at every feature-map cell"),
    Key("anchor.extra_sizes", "more anchor sizes beside `anchor.size`: a list of {l, w, h, z}, metres", added=4,
        before=[]),
    Key("classes.positive", "label types the detector learns (class-agnostic: all one class)"),
    Key("classes.ignored", "label types whose anchors are neither positive nor negative"),
    Key("targets.positive_iou", "BEV IoU at or above which an anchor is positive", range=(0, 1)),
    Key("targets.negative_iou", "BEV IoU below which an anchor is negative", range=(0, 1)),
    Key("targets.best_anchor_tolerance", "IoUs this close to a box's best count as its best anchor too"),
    Key("targets.min_points_in_box", "a labelled box with fewer LiDAR points is ignored", added=2, before=0),
    Key("targets.inside_box_never_negative", "anchors whose centre lies in a labelled box are never negatives",
        added=2, before=False),
    Key("targets.iou", "matching IoU: `rotated` (box as labelled), `nearest_axis` (box turned to the anchors' "
        "nearest axis)", choices=("rotated", "nearest_axis"), added=5, before="rotated"),
    Key("loss.classification", "`eq_1_8` (the paper's normalised cross-entropy) or `focal` (sigmoid focal loss)",
        choices=("eq_1_8", "focal"), added=2, before="eq_1_8"),
    Key("loss.alpha", "eq. 1.8's weight of the positives' term"),
    Key("loss.beta", "eq. 1.8's weight of the negatives' term"),
    Key("loss.focal_alpha", "the focal loss's weight of positives", range=(0, 1), added=2, before=0.25),
    Key("loss.focal_gamma", "the focal loss's focusing exponent", range=(0, None), added=2, before=2.0),
    Key("loss.smooth_l1_threshold", "where the regression loss's smooth-L1 turns from quadratic to linear"),
    Key("augment.box_rotation", "each box turned by up to this many radians with its points (VoxelNet 3.1)"),
    Key("augment.box_translation_std", "each box moved by N(0, this) metres in x and y"),
    Key("augment.global_scale", "the whole cloud scaled by U(low, high)"),
    Key("augment.global_rotation", "the whole cloud turned by up to this many radians"),
    Key("augment.flip_probability", "chance of a left-right flip of the cloud and boxes", range=(0, 1), added=2,
        before=0.0),
    Key("augment.paste", "objects of other training frames pasted in per class (ground-truth sampling), whole "
        "numbers from 0", added=6, before={"Car": 0, "Van": 0, "Truck": 0, "Pedestrian": 0, "Cyclist": 0}),
    Key("augment.paste_min_points", "a training object needs this many points to enter the paste bank",
        range=(1, None), added=6, before=5),
    Key("train.optimizer", "`sgd` (the paper's, with `momentum`), `adam` or `adamw`", choices=("sgd", "adam", "adamw"),
        added=2, before="sgd"),
    Key("train.epochs", "epochs of a run", range=(1, None)),
    Key("train.batch_size", "frames per optimiser step (accumulated one frame at a time by default)", range=(1, None)),
    Key("train.learning_rate", "the rate until `lr_drop_epoch`", range=(0, None)),
    Key("train.lr_drop_epoch", "the epoch after which `learning_rate_after_drop` applies (stretched with --epochs)",
        range=(0, None)),
    Key("train.learning_rate_after_drop", "the rate after the drop", range=(0, None)),
    Key("train.momentum", "SGD's momentum", range=(0, 1)),
    Key("train.weight_decay", "AdamW's decoupled weight decay", range=(0, None), added=2, before=0.0),
    Key("train.clipnorm", "gradients clipped to this global norm", range=(0, None)),
    Key("train.batchnorm_frozen_after_epoch", "BatchNorm's statistics frozen after this epoch (null: never); needs "
        "`inference.batchnorm` moving", added=2, before=None),
    Key("train.ema_decay", "decay of a moving average of the weights, validated and saved (null: none)",
        range=(0, 1), added=3, before=None),
    Key("train.precision", "`fp32`, `bf16`, `fp16` or `auto` (bf16 or fp16 where the device computes it)",
        choices=("fp32", "bf16", "fp16", "auto"), added=2, before="fp32"),
    Key("inference.score_threshold", "boxes scored below it are dropped", range=(0, 1)),
    Key("inference.pre_nms_top_k", "the best-scored boxes kept before NMS", range=(1, None)),
    Key("inference.nms_iou", "BEV IoU at which NMS suppresses a box", range=(0, 1)),
    Key("inference.merge_iou", "each kept box the score-weighted mean of those it suppresses at this BEV IoU "
        "(box voting; null: off)", range=(0, 1), added=2, before=None),
    Key("inference.max_detections", "boxes kept per frame after NMS", range=(1, None)),
    Key("inference.batchnorm", "`frame` (each frame's own statistics) or `moving` (the trained averages)",
        choices=("frame", "moving"), added=2, before="frame"),
)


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
