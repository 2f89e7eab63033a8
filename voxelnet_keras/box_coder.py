"""The box coder of VoxelNet 2.2 (paper eq. 1.1-1.7): residuals of boxes against their anchors, and back."""
import numpy as np

from kitti.geometry import limit_angle


def anchor_diagonal(anchors):
    return np.sqrt(anchors[..., 3] ** 2 + anchors[..., 4] ** 2)


def yaw_residual(box_yaw, anchor_yaw):
    """eq. 1.7 modulo pi, in [-pi/2, pi/2): a box and its half-turn are the same box."""
    return limit_angle(2 * (box_yaw - anchor_yaw)) / 2


def encode(boxes, anchors):
    """Residuals of boxes against their anchors, eq. 1.1-1.7. The yaw residual is taken modulo
    pi (a box and its 180-degree turn are the same box; see docs/deviations.md)."""
    d = anchor_diagonal(anchors)
    return np.stack([(boxes[..., 0] - anchors[..., 0]) / d,                       # (1.1)
                     (boxes[..., 1] - anchors[..., 1]) / d,                       # (1.2)
                     (boxes[..., 2] - anchors[..., 2]) / d,                       # (1.3)
                     np.log(boxes[..., 3] / anchors[..., 3]),                     # (1.4)
                     np.log(boxes[..., 4] / anchors[..., 4]),                     # (1.5)
                     np.log(boxes[..., 5] / anchors[..., 5]),                     # (1.6)
                     yaw_residual(boxes[..., 6], anchors[..., 6])], -1)            # (1.7)


def decode(residuals, anchors):
    """Inverse of `encode`."""
    d = anchor_diagonal(anchors)
    return np.stack([residuals[..., 0] * d + anchors[..., 0], residuals[..., 1] * d + anchors[..., 1],
                     residuals[..., 2] * d + anchors[..., 2], np.exp(residuals[..., 3]) * anchors[..., 3],
                     np.exp(residuals[..., 4]) * anchors[..., 4], np.exp(residuals[..., 5]) * anchors[..., 5],
                     limit_angle(residuals[..., 6] + anchors[..., 6])], -1)
