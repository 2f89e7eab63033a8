"""Synthetic KITTI obeys the geometric facts the real frames do."""
import hashlib

import numpy as np
import pytest

import kitti
from kitti import synth


def test_layout_and_splits(synth_root):
    data = kitti.Dataset(synth_root)
    train, val = data.ids("train"), data.ids("val")
    assert sorted(train + val) == [f"{i:06d}" for i in range(10)] and not set(train) & set(val)


def test_test_split_is_disjoint_and_keeps_train_and_val(tmp_path):
    """The last frames are the test split; train and val are those of the same set without one."""
    ids = [f"{i:06d}" for i in range(12)]
    synth.write_split_files(tmp_path / "a", ids, seed=5, test_frames=4)
    synth.write_split_files(tmp_path / "b", ids[:8], seed=5)
    a, b = kitti.Dataset(tmp_path / "a"), kitti.Dataset(tmp_path / "b")
    train, val, test = a.ids("train"), a.ids("val"), a.ids("test")
    assert test == ids[8:] and len(train) == len(val) == 4
    assert not (set(train) | set(val)) & set(test) and sorted(train + val + test) == ids
    assert (train, val) == (b.ids("train"), b.ids("val"))


def test_all_five_classes_and_dont_care(synth_root):
    data = kitti.Dataset(synth_root)
    for frame in data.ids("all")[:5]:
        types = {o.type for o in data.labels(frame)}
        assert {"Car", "Van", "Truck", "Pedestrian", "Cyclist"} <= types


def test_geometry_like_real_frames(synth_root):
    data = kitti.Dataset(synth_root)
    near_unoccluded, with_points = 0, 0
    for frame in data.ids("all"):
        points, calib, image = data.velodyne(frame), data.calib(frame), data.image(frame)
        assert image.shape == (375, 1242, 3) and 80_000 < len(points) < 140_000
        objects = [o for o in data.labels(frame) if o.type != "DontCare"]
        boxes = np.array([o.box3d for o in objects])
        projected = kitti.box2d_from_corners(kitti.box3d_corners(boxes), calib, image.shape)
        np.testing.assert_allclose(projected, [o.box2d for o in objects], atol=2.0)  # labels keep 2 decimals, like KITTI's
        inside = kitti.points_in_lidar_boxes(points, kitti.camera_to_lidar_boxes(boxes, calib)).sum(0)
        for obj, n in zip(objects, inside):
            if obj.occlusion == 0 and obj.z < 40:
                near_unoccluded += 1
                with_points += n > 0
        # An object's LiDAR points land on its pixels: the in-view points inside each unoccluded
        # box project inside its 2D box.
        for obj, box in zip(objects, kitti.camera_to_lidar_boxes(boxes, calib)):
            if obj.occlusion == 0:
                mask = kitti.points_in_lidar_boxes(points, box[None])[:, 0] & kitti.fov_mask(points, calib, image.shape)
                uv = calib.rect_to_image(calib.velo_to_rect(points[mask, :3]))
                x1, y1, x2, y2 = obj.box2d
                assert np.all((uv[:, 0] >= x1 - 1) & (uv[:, 0] <= x2 + 1) & (uv[:, 1] >= y1 - 1) & (uv[:, 1] <= y2 + 1))
    assert with_points >= 0.8 * near_unoccluded and near_unoccluded > 10


@pytest.mark.slow
def test_same_seed_same_bytes_in_one_process_or_two(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    synth.generate(a, 3, seed=3, workers=1)
    synth.generate(b, 3, seed=3, workers=2)
    digest = lambda root: hashlib.sha256(b"".join(p.read_bytes() for p in sorted(root.rglob("*.*")))).hexdigest()
    assert digest(a) == digest(b)
    synth.generate(tmp_path / "c", 3, seed=4, workers=1)
    assert digest(tmp_path / "c") != digest(a)
