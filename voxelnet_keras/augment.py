"""Training augmentation (VoxelNet 3.2): per-box perturbation, global scaling, global rotation."""
import numpy as np

from kitti.geometry import lidar_bev_rects, limit_angle, points_in_lidar_boxes
from kitti.iou import bev_iou


def rotate_z(xy, angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([xy[..., 0] * c - xy[..., 1] * s, xy[..., 0] * s + xy[..., 1] * c], -1)


def perturb_boxes(points, boxes, rng, max_rotation, translation_std, members=None):
    """Turn each box and its points about the box's vertical axis by U[-r, r] and shift both by
    N(0, std) per axis; a box that then overlaps another box (BEV) is put back. `members`
    (N, G): which points lie in which box, where the caller has counted them already."""
    members = points_in_lidar_boxes(points, boxes) if members is None else members
    points, boxes = points.copy(), boxes.copy()
    for i in rng.permutation(len(boxes)):
        angle = rng.uniform(-max_rotation, max_rotation)
        shift = rng.normal(0, translation_std, 3)
        moved = boxes[i].copy()
        moved[:3] += shift
        moved[6] = limit_angle(moved[6] + angle)
        others = np.delete(boxes, i, axis=0)
        if len(others) and bev_iou(lidar_bev_rects(moved[None]), lidar_bev_rects(others)).max() > 0:
            continue
        mine = members[:, i]
        centre = boxes[i, :2]
        points[mine, :2] = rotate_z(points[mine, :2] - centre, angle) + centre + shift[:2]
        points[mine, 2] += shift[2]
        boxes[i] = moved
    return points, boxes


def global_scale(points, boxes, factor):
    points, boxes = points.copy(), boxes.copy()
    points[:, :3] *= factor
    boxes[:, :6] *= factor
    return points, boxes


def global_rotation(points, boxes, angle):
    points, boxes = points.copy(), boxes.copy()
    points[:, :2] = rotate_z(points[:, :2], angle)
    boxes[:, :2] = rotate_z(boxes[:, :2], angle)
    boxes[:, 6] = limit_angle(boxes[:, 6] + angle)
    return points, boxes


def flip_y(points, boxes):
    """The mirror image across the x axis (left and right swapped): y -> -y, yaw -> -yaw."""
    points, boxes = points.copy(), boxes.copy()
    points[:, 1] *= -1
    boxes[:, 1] *= -1
    boxes[:, 6] = limit_angle(-boxes[:, 6])
    return points, boxes


def augment(points, boxes, rng, config, members=None):
    a = config["augment"]
    points, boxes = perturb_boxes(points, boxes, rng, a["box_rotation"], a["box_translation_std"], members)
    if a["flip_probability"] and rng.uniform() < a["flip_probability"]:   # no draw when off: same stream
        points, boxes = flip_y(points, boxes)
    points, boxes = global_scale(points, boxes, rng.uniform(*a["global_scale"]))
    return global_rotation(points, boxes, rng.uniform(-a["global_rotation"], a["global_rotation"]))
