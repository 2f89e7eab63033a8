"""Anchors at two yaws on every cell of the RPN's output map: the paper's one class-agnostic size,
and any `anchor.extra_sizes` a config adds (the paper has none)."""
import numpy as np

from .config import feature_shape


def anchor_sizes(config):
    """[(l, w, h, z)] of every anchor size: the paper's first, then the config's extra sizes."""
    a = config["anchor"]
    return [(a["size"]["l"], a["size"]["w"], a["size"]["h"], a["z"])] + \
           [(s["l"], s["w"], s["h"], s["z"]) for s in a["extra_sizes"]]


def anchors_per_cell(config):
    """A: every size at every yaw."""
    return len(anchor_sizes(config)) * len(config["anchor"]["yaws_deg"])


def make_anchors(config):
    """(H, W, A, 7) LiDAR anchors [x, y, z, l, w, h, yaw] at the feature cell centres; along A each
    size at each of its yaws, the paper's size first."""
    H, W = feature_shape(config)
    r = config["point_range"]
    x = r["x"][0] + (np.arange(W) + 0.5) * (r["x"][1] - r["x"][0]) / W
    y = r["y"][0] + (np.arange(H) + 0.5) * (r["y"][1] - r["y"][0]) / H
    yaws = np.radians(config["anchor"]["yaws_deg"])
    per_anchor = np.array([(z, l, w, h, yaw) for l, w, h, z in anchor_sizes(config) for yaw in yaws])   # (A, 5)
    yy, xx = np.meshgrid(y, x, indexing="ij")
    centres = np.broadcast_to(np.stack([xx, yy], -1)[:, :, None], (H, W, len(per_anchor), 2))
    return np.concatenate([centres, np.broadcast_to(per_anchor, (H, W, *per_anchor.shape))], -1).astype(np.float32)
