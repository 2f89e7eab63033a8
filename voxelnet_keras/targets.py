"""Anchor labels and residual targets (VoxelNet 2.2; paper eq. 1.1-1.7)."""
import numpy as np

from kitti.geometry import lidar_bev_rects
from kitti.iou import bev_iou_pairs

from .box_coder import encode, yaw_residual

POSITIVE, NEGATIVE, IGNORE = 1, 0, -1


def anchor_box_pairs(anchors, boxes):
    """(anchor index, box index, BEV IoU) of every pair that can overlap. Anchors lie on a regular
    (H, W, A) grid, so each box looks only at the cells within reach instead of all of them."""
    H, W, A, _ = anchors.shape
    flat = anchors.reshape(-1, 7)
    x0, y0 = anchors[0, 0, 0, 0], anchors[0, 0, 0, 1]
    dx = anchors[0, 1, 0, 0] - x0 if W > 1 else 1.0
    dy = anchors[1, 0, 0, 1] - y0 if H > 1 else 1.0
    anchor_reach = np.hypot(flat[:A, 3], flat[:A, 4]).max() / 2          # the largest size's
    pairs_a, pairs_b = [], []
    for b, box in enumerate(boxes):
        reach = anchor_reach + np.hypot(box[3], box[4]) / 2
        rows = np.arange(max(int(np.floor((box[1] - reach - y0) / dy)), 0), min(int(np.ceil((box[1] + reach - y0) / dy)) + 1, H))
        cols = np.arange(max(int(np.floor((box[0] - reach - x0) / dx)), 0), min(int(np.ceil((box[0] + reach - x0) / dx)) + 1, W))
        cells = ((rows[:, None, None] * W + cols[None, :, None]) * A + np.arange(A)[None, None]).ravel()
        pairs_a.append(cells)
        pairs_b.append(np.full(len(cells), b))
    a = np.concatenate(pairs_a) if pairs_a else np.zeros(0, int)
    b = np.concatenate(pairs_b) if pairs_b else np.zeros(0, int)
    iou = bev_iou_pairs(lidar_bev_rects(flat[a]), lidar_bev_rects(boxes[b])) if len(a) else np.zeros(0)
    return a, b, iou


def nearest_axis(boxes):
    """The boxes turned to the nearest multiple of 90 degrees, the anchors' axes (OpenPCDet's
    nearest BEV IoU). A 10.1 x 2.6 m truck 25 degrees off its anchor's axis reaches BEV IoU 0.43
    with it though centred on it (a car 0.61): never positive by IoU, while the same truck at
    5 degrees has ten positives. Matched on the nearest axis, its IoU is that of an aligned truck."""
    turned = boxes.copy()
    turned[:, 6] = np.round(boxes[:, 6] / (np.pi / 2)) * (np.pi / 2)
    return turned


def first_per_anchor(a, score):
    """Indices into the pairs: for each anchor that appears in `a`, its pair of highest `score`."""
    order = np.lexsort((-score, a))
    return order[np.r_[True, a[order][1:] != a[order][:-1]]] if len(order) else order


def best_anchor_pairs(b, iou, n_boxes, tolerance):
    """The pairs in which an anchor reaches its box's best IoU (within `tolerance`). A small
    box lies whole inside many anchors, and all of them tie: a 0.8 x 0.6 m pedestrian has BEV
    IoU 0.0914 with every 3.5 x 1.5 m anchor that holds it, a car at 45 degrees ties its 0 and
    90 degree anchors. All of them are the box's best anchor (as OpenPCDet's assigner has it)."""
    best = np.zeros(n_boxes)
    np.maximum.at(best, b, iou)
    return (iou > 0) & (iou >= best[b] - tolerance)


def aligned_pairs(a, b, tied, boxes, anchors, tolerance=1e-6):
    """Among each box's tied pairs, those whose anchor yaw is the nearest to the box's. A
    pedestrian at 90 degrees to an anchor it lies in would ask that anchor for a yaw residual
    of +pi/2 or -pi/2 (the same box, the sign picked by float noise and flipped by a degree of
    augmentation): the regression, pulled both ways, settles at 0, a box 90 degrees off (on
    synthetic val such anchors' boxes reached median BEV IoU 0.26 against 0.44)."""
    turn = np.abs(yaw_residual(boxes[b, 6], anchors[a, 6]))
    nearest = np.full(len(boxes), np.inf)
    np.minimum.at(nearest, b[tied], turn[tied])
    return tied & (turn <= nearest[b] + tolerance)


def centres_inside(anchors, boxes):
    """bool per (anchor, box) pair: the anchor's centre lies in the box's bird's-eye footprint."""
    d = anchors[:, :2] - boxes[:, :2]
    c, s = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    along, across = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
    return (np.abs(along) <= boxes[:, 3] / 2) & (np.abs(across) <= boxes[:, 4] / 2)


def assign_targets(anchors, boxes, ignored, config):
    """labels (N,) in {1, 0, -1} and residual targets (N, 7) for anchors (H, W, A, 7).

    boxes (G, 7) are LiDAR ground truth; `ignored` (G,) marks classes that are neither
    positive nor negative (Misc, Tram, Person_sitting). An anchor is positive above
    `positive_iou` BEV IoU with a positive box, and so are each positive box's best anchors
    (every anchor tied at its best IoU) of the yaw nearest the box's; negative when below
    `negative_iou` with every box and not a best anchor of any box; otherwise ignored. With
    `inside_box_never_negative`, an anchor whose centre lies in a box's bird's-eye footprint is
    not negative either (one 3.5 x 1.5 m anchor inside a truck reaches IoU 0.35 at few places).
    `iou`: "rotated" (the boxes as they lie) or "nearest_axis" (each box turned to the anchors'
    nearest axis for matching; its residuals still ask for its own yaw)."""
    t = config["targets"]
    flat = anchors.reshape(-1, 7)
    n = len(flat)
    labels = np.full(n, NEGATIVE, np.int8)
    residuals = np.zeros((n, 7), np.float32)
    if len(boxes) == 0:
        return labels, residuals
    a, b, iou = anchor_box_pairs(anchors, nearest_axis(boxes) if t["iou"] == "nearest_axis" else boxes)
    best_any = np.zeros(n)
    np.maximum.at(best_any, a, iou)
    labels[best_any >= t["negative_iou"]] = IGNORE
    pos_iou = np.where(ignored[b], -1.0, iou)
    first = first_per_anchor(a, pos_iou)              # per anchor, its best positive box
    best_box = np.full(n, -1)
    best_pos = np.full(n, -1.0)
    best_box[a[first]], best_pos[a[first]] = b[first], pos_iou[first]
    positive = best_pos > t["positive_iou"]
    tied = best_anchor_pairs(b, iou, len(boxes), t["best_anchor_tolerance"])
    aligned = aligned_pairs(a, b, tied, boxes, flat)
    labels[a[tied & (ignored[b] | ~aligned)]] = IGNORE  # best anchors are never negative
    forced = aligned & ~ignored[b] & ~positive[a]       # best anchors not already positive by IoU
    first = forced.nonzero()[0][first_per_anchor(a[forced], iou[forced])]
    positive[a[first]] = True
    best_box[a[first]] = b[first]
    if t["inside_box_never_negative"]:
        inside = a[centres_inside(flat[a], boxes[b])]
        labels[inside[labels[inside] == NEGATIVE]] = IGNORE
    labels[positive] = POSITIVE
    residuals[positive] = encode(boxes[best_box[positive]], flat[positive])
    return labels, residuals
