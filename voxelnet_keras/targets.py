"""Anchor labels and residual targets (VoxelNet 2.2; paper eq. 1.1-1.7)."""
import numpy as np

from kitti.geometry import lidar_bev_rects, limit_angle
from kitti.iou import bev_iou

POSITIVE, NEGATIVE, IGNORE = 1, 0, -1


def anchor_diagonal(anchors):
    return np.sqrt(anchors[..., 3] ** 2 + anchors[..., 4] ** 2)


def encode(boxes, anchors):
    """Residuals of boxes against their anchors, eq. 1.1-1.7. The yaw residual is taken modulo
    pi (a box and its 180-degree turn are the same box; see README deviations)."""
    d = anchor_diagonal(anchors)
    return np.stack([(boxes[..., 0] - anchors[..., 0]) / d,                       # (1.1)
                     (boxes[..., 1] - anchors[..., 1]) / d,                       # (1.2)
                     (boxes[..., 2] - anchors[..., 2]) / d,                       # (1.3)
                     np.log(boxes[..., 3] / anchors[..., 3]),                     # (1.4)
                     np.log(boxes[..., 4] / anchors[..., 4]),                     # (1.5)
                     np.log(boxes[..., 5] / anchors[..., 5]),                     # (1.6)
                     limit_angle(2 * (boxes[..., 6] - anchors[..., 6])) / 2], -1)  # (1.7)


def decode(residuals, anchors):
    """Inverse of `encode`."""
    d = anchor_diagonal(anchors)
    return np.stack([residuals[..., 0] * d + anchors[..., 0], residuals[..., 1] * d + anchors[..., 1],
                     residuals[..., 2] * d + anchors[..., 2], np.exp(residuals[..., 3]) * anchors[..., 3],
                     np.exp(residuals[..., 4]) * anchors[..., 4], np.exp(residuals[..., 5]) * anchors[..., 5],
                     limit_angle(residuals[..., 6] + anchors[..., 6])], -1)


def assign_targets(anchors, boxes, ignored, config):
    """labels (N,) in {1, 0, -1} and residual targets (N, 7) for flat anchors (N, 7).

    boxes (G, 7) are LiDAR ground truth; `ignored` (G,) marks classes that are neither
    positive nor negative (Misc, Tram, Person_sitting). An anchor is positive above
    `positive_iou` BEV IoU with a positive box, and so is each positive box's best anchor;
    negative when below `negative_iou` with every box; otherwise ignored."""
    n = len(anchors)
    labels = np.full(n, NEGATIVE, np.int8)
    residuals = np.zeros((n, 7), np.float32)
    if len(boxes) == 0:
        return labels, residuals
    iou = bev_iou(lidar_bev_rects(anchors), lidar_bev_rects(boxes))             # (N, G)
    labels[iou.max(1) >= config["targets"]["negative_iou"]] = IGNORE
    pos_iou = np.where(ignored[None], -1.0, iou)
    best_box = pos_iou.argmax(1)
    positive = pos_iou.max(1) > config["targets"]["positive_iou"]
    candidates = np.nonzero(~ignored & (iou.max(0) > 0))[0]
    best_anchor = iou[:, candidates].argmax(0)
    positive[best_anchor] = True
    best_box[best_anchor] = candidates
    labels[positive] = POSITIVE
    residuals[positive] = encode(boxes[best_box[positive]], anchors[positive])
    return labels, residuals
