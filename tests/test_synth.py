"""Synthetic KITTI obeys the geometric facts the real frames do."""
import hashlib

import numpy as np
import pytest

import kitti
from kitti import bodies, streets, synth
from kitti.iou import bev_intersection_pairs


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


# Frame 000123 of the simple scenes (seed 0), as the fusion demo shows it: its figures were measured on these labels.
DEMO_FRAME_LABELS = """\
Car 0.00 3 1.88 212.74 188.26 274.82 222.98 1.43 1.53 3.66 -16.90 2.19 33.38 1.41
Van 0.00 0 -0.23 542.73 172.02 651.25 214.84 2.09 2.06 5.21 -0.73 2.05 36.88 -0.25
Truck 0.13 0 2.09 0.00 21.25 463.55 344.98 3.49 2.81 10.36 -5.69 1.85 13.07 1.68
Pedestrian 0.00 0 0.82 1019.10 176.28 1076.79 256.04 1.65 0.69 0.80 9.27 1.72 15.38 1.37
Cyclist 0.00 0 -3.12 638.67 176.60 684.43 223.72 1.78 0.64 1.73 1.94 1.93 27.73 -3.05
Car 0.00 0 -1.37 485.18 187.74 555.33 234.93 1.40 1.66 3.81 -3.01 1.95 24.58 -1.50
DontCare -1.00 -1 -10.00 679.14 179.93 700.26 196.52 -1.00 -1.00 -1.00 -1000.00 -1000.00 -1000.00 -10.00
"""


def test_the_demo_frame_of_the_simple_scenes_is_unchanged():
    _, _, labels, _ = synth.make_frame(synth.frame_seed(0, "000123"), "simple")
    got = [o.to_line().split() for o in labels]
    want = [line.split() for line in DEMO_FRAME_LABELS.splitlines()]
    assert [g[0] for g in got] == [w[0] for w in want]
    np.testing.assert_allclose(np.array([g[1:] for g in got], float), np.array([w[1:] for w in want], float), atol=0.011)


@pytest.fixture(scope="module")
def layouts():
    """300 street layouts (a third of them test frames, of the held-out shapes), only the labelled objects:
    (held_out, [(owner index, (class, LiDAR box, body shape))], the scene)."""
    calib = synth.calibration()
    out = []
    for seed in range(300):
        scene = synth.Scene()
        rng = np.random.default_rng(seed)
        objects, _ = streets.layout(rng, scene, calib, synth.IMAGE_SHAPE, held_out=seed % 3 == 0)
        labelled = [(k, o) for k, o in enumerate(objects) if synth.camera_label(o[1], calib) is not None]
        out.append((seed % 3 == 0, labelled, scene))
    return out


def test_street_scenes_have_kittis_class_mix_sizes_and_range(layouts):
    objects = [o for _, labelled, _ in layouts for _, o in labelled]
    names = np.array([name for name, _, _ in objects])
    boxes = np.array([box for _, box, _ in objects])
    assert np.mean(names == "Car") >= 0.6 and set(names) == {"Car", "Van", "Truck", "Pedestrian", "Cyclist"}
    trucks = boxes[names == "Truck", 3]
    assert trucks.min() <= 6.0 and trucks.max() >= 14.0
    assert boxes[names == "Car", 3].std() >= 0.3
    assert np.mean(boxes[:, 0] > 50) >= 0.05 and boxes[:, 0].max() <= streets.MAX_DISTANCE + 1


def parked_pair(cars):
    """Two cars whose bumpers are under 2 m apart, parallel (headings within 6 degrees, either way)."""
    for i in range(len(cars)):
        for j in range(i + 1, len(cars)):
            a, b = cars[i], cars[j]
            apart = np.hypot(a[0] - b[0], a[1] - b[1]) - (a[3] + b[3]) / 2
            if apart < 2 and abs(np.sin(a[6] - b[6])) < np.sin(np.radians(6)):
                return True
    return False


def test_parked_rows_in_a_fifth_of_the_frames(layouts):
    with_pair = [parked_pair([box for _, (name, box, _) in labelled if name == "Car"]) for _, labelled, _ in layouts]
    assert np.mean(with_pair) >= 0.2


def test_no_labelled_object_overlaps_anything_else(layouts):
    """Every labelled object's BEV footprint is clear of every other part of the scene that is not its own
    (buildings, walls, fences, trees, poles, other objects); sidewalk slabs and tree crowns lie under or above."""
    for _, labelled, scene in layouts:
        centre, half, yaw, _, _, owner = scene.arrays()
        low = centre[:, 2] - half[:, 2]
        for k, (_, box, _) in labelled:
            top, bottom = box[2] + box[5] / 2, box[2] - box[5] / 2
            others = (owner != k) & (low < top) & (centre[:, 2] + half[:, 2] > bottom + 0.2)
            rects = np.column_stack([centre[others, :2], 2 * half[others, :2], yaw[others]])
            inter = bev_intersection_pairs(np.repeat(box[None, [0, 1, 3, 4, 6]], len(rects), 0), rects)
            assert not np.any(inter > 1e-6), (box, rects[inter > 1e-6])


def test_test_frames_use_only_held_out_shapes(layouts):
    held = {a.name for pool in bodies.ARCHETYPES.values() for a in pool if a.held_out}
    for held_out, labelled, _ in layouts:
        shapes = {body for _, (_, _, body) in labelled}
        assert shapes <= held if held_out else not shapes & held
    for name in bodies.ARCHETYPES:
        assert bodies.archetypes(name, True) and bodies.archetypes(name, False)


def test_rays_on_objects_can_return_nothing():
    """The HDL-64E model: a glass wall returns far fewer rays than a painted one at the same place, dark paint
    fewer at 60 m than at 15 m; the even sensor of the simple scenes returns every ray that hits."""
    def returns(material, reflectance, distance, sensor):
        scene = synth.Scene()
        scene.add((distance, 0.0, 0.0), (0.5, 8.0, 3.0), 0.0, (90, 90, 90), reflectance, 0, material)
        points = synth.lidar_scan(np.random.default_rng(0), scene, sensor)
        return np.sum(np.abs(points[:, 0] - (distance - 0.25)) < 0.2)
    paint = returns("paint", 0.5, 15.0, synth.HDL64E)
    assert returns("glass", 0.5, 15.0, synth.HDL64E) < 0.5 * paint
    assert returns("paint", 0.03, 60.0, synth.HDL64E) < 0.9 * returns("paint", 0.03, 15.0, synth.HDL64E) * (15 / 60)
    scene_rays = returns("glass", 0.5, 15.0, synth.EVEN_64)
    assert scene_rays > 0 and scene_rays == returns("paint", 0.5, 15.0, synth.EVEN_64)


def test_hdl64e_beams_are_two_blocks_of_uneven_spacing():
    gaps = -np.diff(synth.HDL64E.beams)
    assert len(synth.HDL64E.beams) == 64 and gaps[:31].mean() < 0.4 < 0.45 < gaps[32:].mean()


def test_geometry_like_real_frames(synth_root):
    data = kitti.Dataset(synth_root)
    near_unoccluded, with_points = 0, 0
    for frame in data.ids("all"):
        points, calib, image = data.velodyne(frame), data.calib(frame), data.image(frame)
        assert image.shape == (375, 1242, 3) and 80_000 < len(points) < 140_000
        objects = [o for o in data.labels(frame) if o.type != "DontCare"]
        boxes = np.array([o.box3d for o in objects])
        projected = kitti.box2d_from_corners(kitti.box3d_corners(boxes), calib, image.shape)
        # Labels keep 2 decimals, like KITTI's: 0.005 m and 0.005 rad move a box's edge by about 8 px-m / depth.
        depth = np.array([o.z for o in objects])[:, None]
        assert np.all(np.abs(projected - [o.box2d for o in objects]) <= 2.0 + 8.0 / depth)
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
