"""Exact IoU of rotated boxes: bird's-eye view polygons and 3D, vectorised over pairs.

The intersection of two convex quadrilaterals is the convex hull of (a) corners of
each inside the other and (b) crossings of their edges; its area is the shoelace sum
of those points sorted by angle around their mean. Every pair is handled at once.
"""
import numpy as np

EPS = 1e-9


def rect_corners(rects):
    """(N, 5) [cx, cy, length, width, angle] -> (N, 4, 2) corners, counter-clockwise."""
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    half = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64) / 2
    local = half[None] * rects[:, None, 2:4]
    c, s = np.cos(rects[:, 4])[:, None], np.sin(rects[:, 4])[:, None]
    x = local[..., 0] * c - local[..., 1] * s + rects[:, 0:1]
    y = local[..., 0] * s + local[..., 1] * c + rects[:, 1:2]
    return np.stack([x, y], -1)


def _inside(points, poly):
    """points (P, K, 2) inside counter-clockwise convex poly (P, 4, 2), boundary included."""
    edge = np.roll(poly, -1, axis=1) - poly                               # (P, 4, 2)
    rel = points[:, :, None, :] - poly[:, None, :, :]                     # (P, K, 4, 2)
    cross = edge[:, None, :, 0] * rel[..., 1] - edge[:, None, :, 1] * rel[..., 0]
    scale = np.linalg.norm(edge, axis=-1)[:, None, :]
    return np.all(cross >= -1e-7 * scale, axis=-1)


def _edge_crossings(a, b):
    """Crossing points of every edge of a (P, 4, 2) with every edge of b: (P, 16, 2) and a mask."""
    p, r = a[:, :, None, :], (np.roll(a, -1, 1) - a)[:, :, None, :]       # (P, 4, 1, 2)
    q, s = b[:, None, :, :], (np.roll(b, -1, 1) - b)[:, None, :, :]       # (P, 1, 4, 2)
    denom = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]                 # (P, 4, 4)
    qp = q - p
    parallel = np.abs(denom) < EPS
    safe = np.where(parallel, 1.0, denom)
    t = (qp[..., 0] * s[..., 1] - qp[..., 1] * s[..., 0]) / safe
    u = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / safe
    ok = ~parallel & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    points = p + t[..., None] * r
    n = len(a)
    return points.reshape(n, 16, 2), ok.reshape(n, 16)


def polygon_intersection_area(a, b):
    """Intersection areas of pairs of convex counter-clockwise quadrilaterals (P, 4, 2)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(a) == 0:
        return np.zeros(0)
    crossings, crossing_ok = _edge_crossings(a, b)
    points = np.concatenate([a, b, crossings], 1)                         # (P, 24, 2)
    valid = np.concatenate([_inside(a, b), _inside(b, a), crossing_ok], 1)
    count = valid.sum(1)
    centre = (points * valid[..., None]).sum(1) / np.maximum(count, 1)[:, None]
    angle = np.arctan2(points[..., 1] - centre[:, None, 1], points[..., 0] - centre[:, None, 0])
    order = np.argsort(np.where(valid, angle, np.inf), axis=1)
    points = np.take_along_axis(points, order[..., None], 1)
    valid = np.take_along_axis(valid, order, 1)
    # Invalid points (sorted last) repeat the first point: zero-length edges add no area.
    points = np.where(valid[..., None], points, points[:, :1])
    nxt = np.roll(points, -1, 1)
    area = 0.5 * np.abs((points[..., 0] * nxt[..., 1] - points[..., 1] * nxt[..., 0]).sum(1))
    return np.where(count >= 3, area, 0.0)


def bev_intersection_pairs(ra, rb):
    """(P,) intersection areas of BEV rectangles ra[i] and rb[i]; far-apart pairs skip the polygons."""
    ra = np.asarray(ra, dtype=np.float64).reshape(-1, 5)
    rb = np.asarray(rb, dtype=np.float64).reshape(-1, 5)
    inter = np.zeros(len(ra))
    reach = (np.hypot(ra[:, 2], ra[:, 3]) + np.hypot(rb[:, 2], rb[:, 3])) / 2
    near = np.nonzero(np.hypot(ra[:, 0] - rb[:, 0], ra[:, 1] - rb[:, 1]) < reach)[0]
    if len(near):
        inter[near] = polygon_intersection_area(rect_corners(ra[near]), rect_corners(rb[near]))
    return inter


def bev_iou_pairs(ra, rb):
    """(P,) BEV IoU of rectangle pairs [cx, cy, length, width, angle]."""
    ra = np.asarray(ra, dtype=np.float64).reshape(-1, 5)
    rb = np.asarray(rb, dtype=np.float64).reshape(-1, 5)
    inter = bev_intersection_pairs(ra, rb)
    return inter / np.maximum(ra[:, 2] * ra[:, 3] + rb[:, 2] * rb[:, 3] - inter, EPS)


def iou_3d_pairs(ra, za, rb, zb):
    """(P,) 3D IoU of pairs: BEV rectangles with vertical extents [bottom, top]."""
    ra = np.asarray(ra, dtype=np.float64).reshape(-1, 5)
    rb = np.asarray(rb, dtype=np.float64).reshape(-1, 5)
    za = np.asarray(za, dtype=np.float64).reshape(-1, 2)
    zb = np.asarray(zb, dtype=np.float64).reshape(-1, 2)
    overlap_h = np.clip(np.minimum(za[:, 1], zb[:, 1]) - np.maximum(za[:, 0], zb[:, 0]), 0, None)
    inter = bev_intersection_pairs(ra, rb) * overlap_h
    vol_a = ra[:, 2] * ra[:, 3] * (za[:, 1] - za[:, 0])
    vol_b = rb[:, 2] * rb[:, 3] * (zb[:, 1] - zb[:, 0])
    return inter / np.maximum(vol_a + vol_b - inter, EPS)


def _all_pairs(n, m):
    i, j = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    return i.ravel(), j.ravel()


def bev_iou(rects_a, rects_b):
    """(N, M) bird's-eye-view IoU of rotated rectangles [cx, cy, length, width, angle]."""
    ra = np.asarray(rects_a, dtype=np.float64).reshape(-1, 5)
    rb = np.asarray(rects_b, dtype=np.float64).reshape(-1, 5)
    i, j = _all_pairs(len(ra), len(rb))
    return bev_iou_pairs(ra[i], rb[j]).reshape(len(ra), len(rb))


def camera_vertical_extent(boxes):
    """[bottom, top] heights of camera boxes (camera y points down; y is the bottom face)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    return np.column_stack([-boxes[:, 1], -boxes[:, 1] + boxes[:, 3]])


def box2d_iou_pairs(a, b, criterion=-1):
    """(P,) IoU of image-box pairs x1, y1, x2, y2; criterion 0 divides by a's area (KITTI's)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    iw = np.clip(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0, None)
    inter = iw * ih
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    denom = area_a if criterion == 0 else area_a + area_b - inter
    return inter / np.maximum(denom, EPS)

