"""Score maps and regression maps -> boxes: decode, threshold, top-k, rotated BEV NMS, box voting."""
import numpy as np

from kitti.geometry import lidar_bev_rects, limit_angle
from kitti.iou import bev_iou_pairs

from .box_coder import decode, yaw_residual


def rotated_nms(boxes, scores, iou_threshold, max_keep=None, merge_iou=None, clusters=None):
    """Greedy NMS on BEV IoU of LiDAR boxes; indices kept, best first (at most max_keep). The exact
    rotated IoU is computed only for boxes whose circumscribed circles meet (the others cannot
    overlap), which keeps hundreds of candidates cheap. `clusters`, a list, receives per kept box
    the indices of itself and of the boxes it suppresses at BEV IoU at least `merge_iou`."""
    order = np.argsort(-scores, kind="stable")
    rects = lidar_bev_rects(boxes[order])
    centres = boxes[order, :2]
    radii = np.hypot(boxes[order, 3], boxes[order, 4]) / 2
    alive = np.ones(len(order), bool)
    keep = []
    for i in range(len(order)):
        if not alive[i]:
            continue
        keep.append(order[i])
        rest = np.nonzero(alive[i + 1:])[0] + i + 1
        rest = rest[np.hypot(*(centres[rest] - centres[i]).T) < radii[rest] + radii[i]]
        iou = bev_iou_pairs(np.repeat(rects[i:i + 1], len(rest), 0), rects[rest])
        suppressed = iou > iou_threshold
        alive[rest[suppressed]] = False
        if clusters is not None:
            clusters.append(order[np.r_[i, rest[suppressed & (iou >= merge_iou)]]])
        if max_keep is not None and len(keep) == max_keep:
            break
    return np.array(keep, dtype=np.int64)


def merge_clusters(boxes, scores, clusters):
    """Box voting: each cluster's score-weighted mean box. Centre and size are averaged; the yaw
    is the kept box's (the cluster's first) turned by the weighted mean of the others' yaw
    differences to it, each taken modulo pi as the residuals are (a box and its half-turn are
    the same box). One anchor's box is one estimate; its neighbours' are others."""
    merged = np.zeros((len(clusters), 7))
    for m, members in enumerate(clusters):
        b, w = boxes[members], scores[members] / scores[members].sum()
        turn = yaw_residual(b[:, 6], b[0, 6])
        merged[m] = np.r_[w @ b[:, :6], limit_angle(b[0, 6] + w @ turn)]
    return merged


def sigmoid(x):
    return 1 / (1 + np.exp(-x))


def detect(score_logits, regression, anchors, config, score_threshold=None, counts=None):
    """One frame's maps (H, W, A) and (H, W, 7A) -> LiDAR boxes (M, 7) and scores (M,).
    `counts`, a dict, receives the boxes above the threshold ("candidates") and those NMS keeps
    before the `max_detections` cap ("after_nms"), so a cap that hides false positives shows."""
    inf = config["inference"]
    threshold = inf["score_threshold"] if score_threshold is None else score_threshold
    flat_anchors = anchors.reshape(-1, 7)
    scores = sigmoid(np.asarray(score_logits, np.float64).reshape(-1))
    candidates = np.nonzero(scores >= threshold)[0]
    candidates = candidates[np.argsort(-scores[candidates], kind="stable")[:inf["pre_nms_top_k"]]]
    boxes = decode(np.asarray(regression, np.float64).reshape(-1, 7)[candidates], flat_anchors[candidates])
    merge_iou = inf["merge_iou"]                       # null: no merging
    clusters = None if merge_iou is None else []
    keep = rotated_nms(boxes, scores[candidates], inf["nms_iou"], merge_iou=merge_iou, clusters=clusters)
    if counts is not None:
        counts.update(candidates=len(candidates), after_nms=len(keep))
    keep = keep[:inf["max_detections"]]
    if clusters is not None:
        return merge_clusters(boxes, scores[candidates], clusters[:len(keep)]), scores[candidates][keep]
    return boxes[keep], scores[candidates][keep]

