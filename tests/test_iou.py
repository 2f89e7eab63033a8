"""Rotated-box IoU against hand-computed cases and a brute-force raster."""
import numpy as np
import pytest

from kitti.geometry import camera_bev_rects
from kitti.iou import _all_pairs, bev_iou, box2d_iou_pairs, camera_vertical_extent, iou_3d_pairs


def iou_3d(rects_a, z_a, rects_b, z_b):
    """(N, M) 3D IoU from the pairwise one, for the checks below."""
    ra, rb = np.asarray(rects_a, float).reshape(-1, 5), np.asarray(rects_b, float).reshape(-1, 5)
    za, zb = np.asarray(z_a, float).reshape(-1, 2), np.asarray(z_b, float).reshape(-1, 2)
    i, j = _all_pairs(len(ra), len(rb))
    return iou_3d_pairs(ra[i], za[i], rb[j], zb[j]).reshape(len(ra), len(rb))


def camera_boxes_iou_3d(a, b):
    return iou_3d(camera_bev_rects(a), camera_vertical_extent(a), camera_bev_rects(b), camera_vertical_extent(b))


def box2d_iou(a, b, criterion=-1):
    a, b = np.asarray(a, float).reshape(-1, 4), np.asarray(b, float).reshape(-1, 4)
    i, j = _all_pairs(len(a), len(b))
    return box2d_iou_pairs(a[i], b[j], criterion).reshape(len(a), len(b))


def test_identical_disjoint_nested_rotated():
    a = [0, 0, 4, 2, 0.3]
    assert bev_iou([a], [a])[0, 0] == pytest.approx(1)
    assert bev_iou([a], [[10, 10, 4, 2, 0.3]])[0, 0] == 0
    # A 2x2 square inside a 4x4 square: 4 / 16.
    assert bev_iou([[0, 0, 4, 4, 0.7]], [[0, 0, 2, 2, 0.7]])[0, 0] == pytest.approx(0.25)
    # A 4x2 box and itself turned 90 degrees: overlap 2x2 = 4, union 8 + 8 - 4.
    assert bev_iou([[0, 0, 4, 2, 0]], [[0, 0, 4, 2, np.pi / 2]])[0, 0] == pytest.approx(4 / 12)
    # A unit square and itself turned 45 degrees: octagon of area 2(sqrt 2 - 1).
    inter = 2 * (np.sqrt(2) - 1)
    assert bev_iou([[0, 0, 1, 1, 0]], [[0, 0, 1, 1, np.pi / 4]])[0, 0] == pytest.approx(inter / (2 - inter))
    # Half-shifted squares: 2 / (4 + 4 - 2).
    assert bev_iou([[0, 0, 2, 2, 0]], [[1, 0, 2, 2, 0]])[0, 0] == pytest.approx(2 / 6)


def raster_iou(a, b, n=800):
    def inside(r, x, y):
        dx, dy = x - r[0], y - r[1]
        c, s = np.cos(r[4]), np.sin(r[4])
        return (np.abs(dx * c + dy * s) <= r[2] / 2) & (np.abs(-dx * s + dy * c) <= r[3] / 2)
    x, y = np.meshgrid(np.linspace(-6, 6, n), np.linspace(-6, 6, n))
    ia, ib = inside(a, x, y), inside(b, x, y)
    return (ia & ib).sum() / (ia | ib).sum()


def test_against_raster():
    rng = np.random.default_rng(1)
    a = np.column_stack([rng.uniform(-1, 1, (12, 2)), rng.uniform(1, 4, (12, 2)), rng.uniform(-3, 3, 12)])
    b = np.column_stack([rng.uniform(-1, 1, (12, 2)), rng.uniform(1, 4, (12, 2)), rng.uniform(-3, 3, 12)])
    exact = bev_iou(a, b)
    for i in range(12):
        for j in (0, 5, 11):
            assert exact[i, j] == pytest.approx(raster_iou(a[i], b[j]), abs=0.01)


def test_3d_and_camera_boxes():
    # Same footprint, heights [0, 2] and [1, 3]: 1/3 of the volume each; IoU 1 / 3.
    r = [[0, 0, 2, 2, 0]]
    assert iou_3d(r, [[0, 2]], r, [[1, 3]])[0, 0] == pytest.approx(1 / 3)
    # Camera boxes: y is the bottom, heights grow upward (towards -y).
    a = [[0, 2.0, 10, 2.0, 1.6, 4.0, 0.2]]
    b = [[0, 1.0, 10, 2.0, 1.6, 4.0, 0.2]]
    assert camera_boxes_iou_3d(a, b)[0, 0] == pytest.approx(1 / 3)
    assert camera_boxes_iou_3d(a, a)[0, 0] == pytest.approx(1)


def test_box2d_iou_and_area_criterion():
    a, b = [[0, 0, 10, 10]], [[5, 0, 15, 10]]
    assert box2d_iou(a, b)[0, 0] == pytest.approx(50 / 150)
    assert box2d_iou(a, b, criterion=0)[0, 0] == pytest.approx(0.5)
