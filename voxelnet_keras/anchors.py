"""One class-agnostic anchor size at two yaws on every cell of the RPN's output map."""
import numpy as np

from .config import feature_shape


def make_anchors(config):
    """(H, W, A, 7) LiDAR anchors [x, y, z, l, w, h, yaw] at the feature cell centres."""
    H, W = feature_shape(config)
    r = config["point_range"]
    a = config["anchor"]
    x = r["x"][0] + (np.arange(W) + 0.5) * (r["x"][1] - r["x"][0]) / W
    y = r["y"][0] + (np.arange(H) + 0.5) * (r["y"][1] - r["y"][0]) / H
    yaws = np.radians(a["yaws_deg"])
    yy, xx, aa = np.meshgrid(y, x, yaws, indexing="ij")
    size = a["size"]
    return np.stack([xx, yy, np.full_like(xx, a["z"]), np.full_like(xx, size["l"]),
                     np.full_like(xx, size["w"]), np.full_like(xx, size["h"]), aa], -1).astype(np.float32)
