"""VoxelNet's numpy side: voxels, anchors, targets, residuals, augmentation, NMS."""
import json
import re

import numpy as np
import pytest

import kitti
from kitti.frame import read_frame
from kitti.geometry import lidar_bev_rects
from kitti.iou import bev_iou
from voxelnet_keras.anchors import make_anchors
from voxelnet_keras.augment import augment, flip_y, perturb_boxes
from voxelnet_keras.config import grid_shape, load_config
from kitti.io import finite_points
from voxelnet_keras.data import FrameSource, ground_truth
from voxelnet_keras.paste import paste_objects
from voxelnet_keras.postprocess import merge_clusters, rotated_nms
from voxelnet_keras.box_coder import decode, encode, yaw_residual
from voxelnet_keras.targets import IGNORE, NEGATIVE, POSITIVE, anchor_box_pairs, assign_targets
from voxelnet_keras.voxelize import voxelize

PAPER = load_config("paper")


def fov_cloud(sample, frame):
    points, calib = sample.velodyne(frame), sample.calib(frame)
    return points[kitti.fov_mask(points, calib, sample.image(frame).shape)]


def brute_force_voxels(points, config):
    """Per-point loop: voxel index -> its points, in order."""
    lo = np.array([config["point_range"][a][0] for a in "xyz"], np.float32)
    size = np.array([config["voxel_size"][a] for a in "xyz"], np.float32)
    D, H, W = grid_shape(config)
    voxels = {}
    for p in points:
        i = np.floor((p[:3] - lo) / size).astype(int)        # float32, as the voxeliser
        if 0 <= i[0] < W and 0 <= i[1] < H and 0 <= i[2] < D:
            voxels.setdefault((i[2], i[1], i[0]), []).append(p)
    return voxels


def test_voxelize_equals_brute_force_on_real_frames(sample):
    for frame in ("000000", "000002"):
        points = fov_cloud(sample, frame)
        v = voxelize(points, PAPER, np.random.default_rng(0))
        reference = brute_force_voxels(points, PAPER)
        assert v["features"].shape == (len(reference), 45, 7)     # every non-empty voxel kept
        assert v["coords"].dtype == np.int32 and v["features"].dtype == np.float32
        for feats, coord, n in zip(v["features"], v["coords"], v["num_points"]):
            mine = np.array(reference[tuple(coord)])
            assert n == min(len(mine), 45)
            kept = feats[:n, :4]
            # The kept points are the voxel's own, without repetition; padding is zero.
            assert len({tuple(p) for p in kept}) == n and all(tuple(p) in {tuple(q) for q in mine} for p in kept)
            assert not feats[n:].any()
            np.testing.assert_allclose(feats[:n, 4:], kept[:, :3] - kept[:, :3].mean(0), atol=1e-5)


def test_centre_offsets_say_where_in_its_voxel_a_point_lies(sample, tmp_path):
    """`voxel_offsets: [mean, centre]` (the demo config): features 7-9 are a point minus its voxel's
    centre, within half a voxel; 4-6 stay the paper's offsets to the voxel mean."""
    demo = load_config("demo")
    lo = np.array([demo["point_range"][a][0] for a in "xyz"])
    size = np.array([demo["voxel_size"][a] for a in "xyz"])
    points = fov_cloud(sample, "000000")
    v = voxelize(points, demo, np.random.default_rng(0))
    assert v["features"].shape[-1] == 10
    for feats, coord, n in zip(v["features"], v["coords"], v["num_points"]):
        centre = lo + (coord[::-1] + 0.5) * size
        np.testing.assert_allclose(feats[:n, 7:], feats[:n, :3] - centre, atol=1e-5)
        assert np.all(np.abs(feats[:n, 7:]) <= size / 2 + 1e-5)
        np.testing.assert_allclose(feats[:n, 4:7], feats[:n, :3] - feats[:n, :3].mean(0), atol=1e-5)
    (tmp_path / "c.json").write_text(json.dumps({"base": "demo", "voxel_offsets": ["mean", "center"]}))
    with pytest.raises(ValueError, match=re.escape("config key 'voxel_offsets' is ['mean', 'center']; each item one "
                                                   "of mean, centre")):
        load_config(tmp_path / "c.json")


def test_voxels_over_t_are_sampled_at_random():
    points = np.column_stack([np.full((100, 3), [10.05, 0.05, -0.9]) + np.random.default_rng(0).uniform(0, 0.1, (100, 3)),
                              np.arange(100)]).astype(np.float32)
    a = voxelize(points, PAPER, np.random.default_rng(1))
    b = voxelize(points, PAPER, np.random.default_rng(2))
    assert a["num_points"].tolist() == [45]
    assert set(a["features"][0, :, 3]) != set(b["features"][0, :, 3])


def test_literal_min_points_rule(sample):
    literal = dict(PAPER, min_points_per_voxel=45)
    counts = [len(voxelize(fov_cloud(sample, f), literal)["coords"]) for f in sample.ids("sample")]
    assert max(counts) < 50      # the paper's literal "fewer than 45 points" drops nearly everything


def test_anchor_count_and_placement():
    anchors = make_anchors(PAPER)
    assert anchors.shape == (200, 176, 2, 7) and anchors.reshape(-1, 7).shape[0] == 70_400
    np.testing.assert_allclose(anchors[0, 0, 0], [0.2, -39.8, -0.8, 3.5, 1.5, 1.7, 0], atol=1e-5)
    np.testing.assert_allclose(anchors[-1, -1, 1], [70.2, 39.8, -0.8, 3.5, 1.5, 1.7, np.pi / 2], atol=1e-5)
    np.testing.assert_allclose(np.diff(anchors[0, :, 0, 0]), 0.4, atol=1e-5)


def with_extra_sizes(config, *sizes):
    """`config` with anchor.extra_sizes (l, w, h, z) added."""
    config = json.loads(json.dumps(config))
    config["anchor"]["extra_sizes"] = [dict(zip("lwhz", s)) for s in sizes]
    return config


VAN_TRUCK = with_extra_sizes(PAPER, (5.1, 1.9, 2.2, -0.65), (10.1, 2.6, 3.3, -0.1))


def test_extra_anchor_sizes_follow_the_papers_at_both_yaws():
    anchors = make_anchors(VAN_TRUCK)
    assert anchors.shape == (200, 176, 6, 7)
    np.testing.assert_array_equal(anchors[..., :2], np.repeat(make_anchors(PAPER)[..., :1, :2], 6, 2))
    np.testing.assert_array_equal(anchors[..., :2, :], make_anchors(PAPER))      # the paper's size first
    np.testing.assert_allclose(anchors[7, 9, :, 2:], [[-0.8, 3.5, 1.5, 1.7, 0], [-0.8, 3.5, 1.5, 1.7, np.pi / 2],
                                                      [-0.65, 5.1, 1.9, 2.2, 0], [-0.65, 5.1, 1.9, 2.2, np.pi / 2],
                                                      [-0.1, 10.1, 2.6, 3.3, 0], [-0.1, 10.1, 2.6, 3.3, np.pi / 2]],
                               atol=1e-6)


def test_a_truck_sized_anchor_makes_a_truck_positive_by_iou_near_its_centre():
    """A 10.1 x 2.6 m truck reaches BEV IoU 5.25 / 26.3 = 0.20 with the 3.5 x 1.5 m anchor: positive
    only as a best anchor, with a length residual log(10.1 / 3.5) = 1.06. With a truck-sized anchor
    the anchors at its centre cell are positive by IoU and ask for residuals near zero."""
    truck = np.array([[20.2, 0.2, -0.1, 10.1, 2.6, 3.3, 0.0]], np.float32)   # on an anchor cell centre
    for config, best_iou, length_residual in ((PAPER, 0.20, np.log(10.1 / 3.5)), (VAN_TRUCK, 1.0, 0.0)):
        labels, residuals = assign_targets(make_anchors(config), truck, np.array([False]), config)
        iou = kitti.bev_iou(make_anchors(config).reshape(-1, 7)[:, [0, 1, 3, 4, 6]], truck[:, [0, 1, 3, 4, 6]])[:, 0]
        assert iou.max() == pytest.approx(best_iou, abs=0.01)
        at_best = np.argmax(iou)
        assert labels[at_best] == POSITIVE
        assert residuals[at_best, 3] == pytest.approx(length_residual, abs=1e-5)
    assert ((labels == POSITIVE) == (iou > 0.5)).all()          # with the truck's size: positives by IoU alone


def test_every_overlapping_pair_is_found_with_the_largest_anchor_size():
    """anchor_box_pairs looks only at cells within reach: the reach of the largest anchor, or a
    truck-sized anchor 7.5 m along a truck (2.6 m of overlap) is missed."""
    grid = make_anchors(VAN_TRUCK)
    truck = np.array([[20.2, 0.2, -0.1, 10.1, 2.6, 3.3, 0.3]], np.float32)
    a, _, iou = anchor_box_pairs(grid, truck)
    brute = kitti.bev_iou(grid.reshape(-1, 7)[:, [0, 1, 3, 4, 6]], truck[:, [0, 1, 3, 4, 6]])[:, 0]
    assert set(a[iou > 0]) == set(np.nonzero(brute > 0)[0])
    np.testing.assert_allclose(np.sort(iou[iou > 0]), np.sort(brute[brute > 0]), atol=1e-9)


@pytest.mark.parametrize("axis", [0.0, np.pi / 2, -np.pi])
def test_nearest_axis_iou_matches_a_turned_truck_like_an_aligned_one(axis):
    """targets.iou "nearest_axis": a truck 25 degrees off an anchor axis, centred on an anchor cell,
    has rotated BEV IoU 0.43 at best (no positive by IoU, only its best anchors); matched on the
    nearest axis it gets the positives of the same truck lying on that axis, each asked for the
    truck's own yaw (residual 25 degrees, eq. 1.7)."""
    nearest = dict(VAN_TRUCK, targets=dict(VAN_TRUCK["targets"], iou="nearest_axis"))
    grid = make_anchors(VAN_TRUCK)
    aligned = np.array([[20.2, 0.2, -0.1, 10.1, 2.6, 3.3, axis]], np.float32)
    turned = aligned.copy()
    turned[0, 6] += np.radians(25)
    no = np.zeros(1, bool)
    on_axis, _ = assign_targets(grid, aligned, no, VAN_TRUCK)
    rotated, _ = assign_targets(grid, turned, no, VAN_TRUCK)
    matched, residuals = assign_targets(grid, turned, no, nearest)
    iou = kitti.bev_iou(grid.reshape(-1, 7)[:, [0, 1, 3, 4, 6]], turned[:, [0, 1, 3, 4, 6]])[:, 0]
    assert iou.max() == pytest.approx(0.43, abs=0.01)
    assert (rotated == POSITIVE).sum() <= 2 < 10 <= (on_axis == POSITIVE).sum()
    np.testing.assert_array_equal(matched, on_axis)
    np.testing.assert_allclose(residuals[matched == POSITIVE, 6], np.radians(25), atol=1e-5)
    np.testing.assert_array_equal(assign_targets(grid, aligned, no, nearest)[0], on_axis)   # aligned: no change


def test_an_unknown_target_iou_is_named(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"name": "c", "base": "paper", "targets": {"iou": "axis"}}))
    with pytest.raises(ValueError, match="config key 'targets.iou' is 'axis'; one of rotated, nearest_axis"):
        load_config(str(path))
    path.write_text(json.dumps({"name": "c", "base": "paper", "targets": {"iou": "nearest_axis"},
                                "anchor": {"yaws_deg": [0, 45, 90, 135]}}))
    with pytest.raises(ValueError, match=re.escape("'anchor.yaws_deg' has [45, 135]; use anchors at multiples of 90")):
        load_config(str(path))


def test_a_malformed_extra_anchor_size_is_named(tmp_path):
    for size, shown in (({"l": 10.1, "w": 2.6, "h": 3.3}, "'h': 3.3}"), ({"l": 0, "w": 2.6, "h": 3.3, "z": 0}, "'l': 0")):
        path = tmp_path / "c.json"
        path.write_text(json.dumps({"name": "c", "base": "paper", "anchor": {"extra_sizes": [size]}}))
        with pytest.raises(ValueError, match=re.escape("c.json: config key 'anchor.extra_sizes' is ") + ".*"
                           + re.escape(shown) + ".* at item 0; expected .*l, w, h above 0"):
            load_config(str(path))


def test_residuals_round_trip_and_equations():
    anchors = make_anchors(PAPER).reshape(-1, 7)[:50].astype(np.float64)
    rng = np.random.default_rng(0)
    boxes = anchors + np.column_stack([rng.normal(0, 1, (50, 3)), np.zeros((50, 3)), rng.uniform(-1.5, 1.5, 50)])
    boxes[:, 3:6] *= rng.uniform(0.3, 3, (50, 3))
    residuals = encode(boxes, anchors)
    d = np.sqrt(3.5 ** 2 + 1.5 ** 2)
    np.testing.assert_allclose(residuals[:, 0], (boxes[:, 0] - anchors[:, 0]) / d)       # eq. 1.1
    np.testing.assert_allclose(residuals[:, 2], (boxes[:, 2] - anchors[:, 2]) / d)       # eq. 1.3
    np.testing.assert_allclose(residuals[:, 4], np.log(boxes[:, 4] / 1.5))               # eq. 1.5
    np.testing.assert_allclose(decode(residuals, anchors), boxes, atol=1e-9)


def test_target_assignment_on_hand_made_boxes():
    grid = make_anchors(PAPER)
    anchors = grid.reshape(-1, 7)
    on_anchor = anchors[1000].copy()                       # a car exactly on an anchor
    shifted = anchors[20000].copy()
    shifted[0] += 1.0                                      # 1 m along: IoU (2.5*1.5)/(2*5.25-3.75) = 0.56
    misc = anchors[40000].copy()
    ped = anchors[60000].copy()
    ped[3:6] = [0.8, 0.6, 1.7]                             # far below 0.5 with every anchor
    boxes = np.stack([on_anchor, shifted, misc, ped])
    labels, residuals = assign_targets(grid, boxes, np.array([False, False, True, False]), PAPER)
    assert labels[1000] == POSITIVE and np.allclose(residuals[1000], 0)
    assert labels[20000] == POSITIVE
    assert labels[40000] == IGNORE                         # Misc: neither positive nor negative
    # The pedestrian's best anchors (every anchor that holds it whole ties at 0.48 / 5.25) of its
    # own yaw are positive, those at 90 degrees to it ignored; the rest of its neighbours negative.
    ped_iou = kitti.bev_iou(anchors[:, [0, 1, 3, 4, 6]], ped[None, [0, 1, 3, 4, 6]])[:, 0]
    assert ped_iou.max() == pytest.approx(0.48 / 5.25, rel=1e-3)
    tied = ped_iou > ped_iou.max() - 1e-6
    same_yaw = np.isclose(anchors[:, 6], ped[6])
    assert (tied & same_yaw).sum() > 1 and (tied & ~same_yaw).sum() > 1
    assert np.all(labels[tied & same_yaw] == POSITIVE) and np.all(labels[tied & ~same_yaw] == IGNORE)
    assert np.all(labels[(ped_iou > 0) & ~tied] == NEGATIVE)
    far = np.linalg.norm(anchors[:, :2] - boxes[:, None, :2], axis=-1).min(0) > 6
    assert np.all(labels[far] == NEGATIVE)
    # Four cells (1.6 m) along: IoU 1.9*1.5 / (2*5.25 - 2.85) = 0.37, between 0.35 and 0.5: ignored.
    assert labels[1008] == IGNORE
    # The 90-degree twin on box 0's own cell: IoU 2.25 / 8.25 = 0.27, negative.
    assert labels[1001] == NEGATIVE
    no_boxes, _ = assign_targets(grid, np.zeros((0, 7)), np.zeros(0, bool), PAPER)
    assert np.all(no_boxes == NEGATIVE)                    # a frame without labels: all negative


@pytest.mark.parametrize("name, size, yaw", [("truck", (10.0, 2.6, 3.5), 0.0), ("pedestrian", (0.8, 0.6, 1.7), 0.3),
                                             ("diagonal car", (4.2, 1.8, 1.5), np.pi / 4)])
def test_anchors_centred_inside_a_box_are_never_negative(name, size, yaw):
    """With inside_box_never_negative, every anchor whose centre lies in the box's footprint is
    positive or ignored; without it, some are negative (a truck's, a diagonal car's); anchors
    outside the footprint are labelled alike by both rules."""
    box = np.array([[20.1, 3.3, -0.8, *size, yaw]])
    on, off = (dict(PAPER, targets=dict(PAPER["targets"], inside_box_never_negative=rule)) for rule in (True, False))
    grid = make_anchors(PAPER)
    anchors = grid.reshape(-1, 7)
    rel = anchors[:, :2] - box[0, :2]
    along = rel[:, 0] * np.cos(yaw) + rel[:, 1] * np.sin(yaw)
    across = -rel[:, 0] * np.sin(yaw) + rel[:, 1] * np.cos(yaw)
    inside = (np.abs(along) <= size[0] / 2) & (np.abs(across) <= size[1] / 2)
    assert inside.sum() >= 2
    with_rule, without = (assign_targets(grid, box, np.zeros(1, bool), cfg)[0] for cfg in (on, off))
    assert not np.any(with_rule[inside] == NEGATIVE)
    assert np.all(with_rule[~inside] == without[~inside])
    assert np.all(with_rule[inside & (without != NEGATIVE)] == without[inside & (without != NEGATIVE)])
    if name != "pedestrian":
        assert np.any(without[inside] == NEGATIVE)


def test_flip_mirrors_points_and_boxes_and_keeps_points_in_their_box(sample):
    points = sample.velodyne("000000")
    objects = [o for o in sample.labels("000000") if o.type != "DontCare"]
    boxes = kitti.camera_to_lidar_boxes(np.array([o.box3d for o in objects]), sample.calib("000000"))
    flipped_points, flipped_boxes = flip_y(points, boxes)
    np.testing.assert_array_equal(flipped_points[:, 1], -points[:, 1])
    np.testing.assert_array_equal(flipped_points[:, [0, 2, 3]], points[:, [0, 2, 3]])
    np.testing.assert_allclose(flip_y(*flip_y(points, boxes))[1], boxes, atol=1e-6)
    np.testing.assert_array_equal(kitti.points_in_lidar_boxes(flipped_points, flipped_boxes),
                                  kitti.points_in_lidar_boxes(points, boxes))


def test_augmentation_keeps_points_in_boxes_and_reverts_collisions(sample):
    source = FrameSource(sample.root, PAPER)
    f = read_frame(source.data, "000001")
    points, calib = f.points, f.calib
    boxes, _ = ground_truth(sample.labels("000001"), calib, PAPER)
    before = kitti.points_in_lidar_boxes(points, boxes).sum(0)
    for seed in range(5):
        p, b = augment(points, boxes, np.random.default_rng(seed), PAPER)
        after = kitti.points_in_lidar_boxes(p, b).sum(0)
        assert np.all(after >= before)                     # every box keeps its points
        counted = augment(points, boxes, np.random.default_rng(seed), PAPER, kitti.points_in_lidar_boxes(points, boxes))
        np.testing.assert_array_equal(counted[0], p)       # the caller's count serves as its own
    # Two boxes side by side: any shift of one makes them overlap, so it is put back.
    twins = np.array([[10, 0, -1, 4, 2, 1.5, 0], [10, 2.0001, -1, 4, 2, 1.5, 0]], dtype=np.float64)
    _, moved = perturb_boxes(np.zeros((0, 4), np.float32), twins, np.random.default_rng(0), 0.3, 1.0)
    assert kitti.bev_iou(moved[:1, [0, 1, 3, 4, 6]], moved[1:, [0, 1, 3, 4, 6]])[0, 0] == 0
    assert (moved != twins).any(1).sum() <= 1


def pasting(config, counts):
    return {**config, "augment": {**config["augment"], "paste": {**config["augment"]["paste"], **counts}}}


def test_the_object_bank_holds_the_seen_objects_of_the_pasted_classes(sample):
    """fill_bank keeps the Cars (the only pasted class here) that are not ignored and hold at least
    paste_min_points points, with exactly their points; nothing without augmentation or counts."""
    config = pasting(PAPER, {"Car": 3})
    source = FrameSource(sample.root, config, augment=True)
    frames = sample.ids("sample")
    source.fill_bank(frames)
    expected = 0
    for frame in frames:
        f = read_frame(source.data, frame)
        points, calib = f.points, f.calib
        cars = [o for o in sample.labels(frame) if o.type == "Car"]
        boxes = kitti.camera_to_lidar_boxes(np.array([o.box3d for o in cars]).reshape(-1, 7), calib)
        expected += int((kitti.points_in_lidar_boxes(points, boxes).sum(0) >= 5).sum())
    assert expected >= 5 and len(source.bank) == expected
    for obj in source.bank:
        assert obj.name == "Car" and len(obj.points) >= 5
        assert kitti.points_in_lidar_boxes(obj.points, obj.box).all()
    for quiet in (FrameSource(sample.root, config), FrameSource(sample.root, PAPER, augment=True)):
        quiet.fill_bank(frames)
        assert quiet.bank == []


def test_the_bank_report_names_a_pasted_class_the_training_split_lacks(sample):
    """`demo` pastes vans, trucks, pedestrians and cyclists; the six sample frames label no van and
    one truck, two pedestrians and one cyclist, each seen by at least 5 points: the report says so,
    and says nothing when nothing is pasted."""
    frames = sample.ids("sample")
    source = FrameSource(sample.root, load_config("demo"), augment=True)
    source.fill_bank(frames)
    assert source.bank_report() == ("ground-truth sampling: a bank of 0 Van, 1 Truck, 2 Pedestrian, 1 Cyclist "
                                    "(objects with at least 5 points); no Van of the training split qualifies, "
                                    "so none is pasted")
    for quiet in (FrameSource(sample.root, load_config("demo")), FrameSource(sample.root, PAPER, augment=True)):
        quiet.fill_bank(frames)
        assert quiet.bank_report() is None


def test_pasted_objects_overlap_nothing_and_replace_the_points_where_they_stand(sample):
    """Each pasted box comes from another frame, overlaps no box of the frame nor another pasted box
    (BEV), holds exactly its own points (the frame's points there are taken out), and the frame's
    own boxes keep theirs; with nothing to paste, the frame and the random stream are untouched."""
    config = pasting(PAPER, {"Car": 4, "Pedestrian": 2, "Cyclist": 2})
    source = FrameSource(sample.root, config, augment=True)
    frames = sample.ids("sample")
    source.fill_bank(frames)
    pasted_any = 0
    for seed, frame in enumerate(frames):
        points, boxes, ignored, members = source.frame(frame)
        p, b, ig, m = paste_objects(points, boxes, ignored, members, source.bank, config["augment"]["paste"],
                                    np.random.default_rng(seed), frame)
        new = b[len(boxes):]
        pasted_any += len(new)
        np.testing.assert_array_equal(b[:len(boxes)], boxes)
        assert not ig[len(boxes):].any() and np.array_equal(ig[:len(boxes)], ignored)
        rects = lidar_bev_rects(b)
        overlap = bev_iou(rects, rects) > 0
        assert not (overlap & ~np.eye(len(b), dtype=bool))[len(boxes):].any()
        np.testing.assert_array_equal(m, kitti.points_in_lidar_boxes(p, b))
        for k, box in enumerate(new):
            own = [o for o in source.bank if np.array_equal(o.box, box)]
            assert len(own) == 1 and own[0].frame_id != frame
            assert m[:, len(boxes) + k].sum() == len(own[0].points)
        np.testing.assert_array_equal(m[:, :len(boxes)].sum(0), members.sum(0))
    assert pasted_any >= 3
    points, boxes, ignored, members = source.frame(frames[0])
    rng = np.random.default_rng(0)
    same = paste_objects(points, boxes, ignored, members, source.bank, {"Car": 0}, rng, frames[0])
    assert all(x is y for x, y in zip(same, (points, boxes, ignored, members)))
    assert rng.uniform() == np.random.default_rng(0).uniform()


def test_kept_frames_give_the_same_examples_and_stay_unchanged(sample):
    """Augmented examples of two epochs from a FrameSource that keeps what it read equal those of
    one that reads every frame afresh; what it keeps is read-only, so no augmentation can edit it."""
    kept, fresh = FrameSource(sample.root, PAPER, augment=True), FrameSource(sample.root, PAPER, augment=True, cache_bytes=0)
    frames = sample.ids("sample")[:2]
    for epoch in (1, 2):
        for frame in frames:
            a, b = kept.example(frame, epoch), fresh.example(frame, epoch)
            assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    assert sorted(kept._frames) == frames and not fresh._frames
    assert not any(array.flags.writeable for array in kept.frame(frames[0]))


def test_nms_on_known_overlaps():
    boxes = np.array([[0, 0, 0, 4, 2, 1.5, 0], [0.2, 0, 0, 4, 2, 1.5, 0], [10, 0, 0, 4, 2, 1.5, 0],
                      [0, 0, 0, 4, 2, 1.5, np.pi / 2]])
    scores = np.array([0.9, 0.95, 0.5, 0.8])
    assert rotated_nms(boxes, scores, 0.5).tolist() == [1, 3, 2]   # box 0 overlaps box 1 by 0.9
    assert rotated_nms(boxes, scores, 0.1).tolist() == [1, 2]      # the crossed box overlaps 1/3


def test_box_voting_is_the_score_weighted_mean_of_a_cluster():
    """Hand computation: a box scored 0.75 and one scored 0.25 that overlaps it by 0.62, whose yaw
    is the first's half-turned and 0.1 rad on (the same box turned by 0.1); a far box alone."""
    boxes = np.array([[0, 0, -1, 4, 2, 1.5, np.pi / 2 - 0.05], [0.4, 0.2, -1, 4.4, 2.2, 1.7, -np.pi / 2 + 0.05],
                      [20, 0, -1, 4, 2, 1.5, 0.3]])
    scores = np.array([0.75, 0.25, 0.6])
    clusters = []
    assert rotated_nms(boxes, scores, 0.1, merge_iou=0.5, clusters=clusters).tolist() == [0, 2]
    assert [c.tolist() for c in clusters] == [[0, 1], [2]]
    merged = merge_clusters(boxes, scores, clusters)
    np.testing.assert_allclose(merged[0], [0.1, 0.05, -1, 4.1, 2.05, 1.55, np.pi / 2 - 0.025], atol=1e-12)
    np.testing.assert_allclose(merged[1], boxes[2], atol=1e-12)
    clusters = []                                          # below merge_iou it stays alone
    rotated_nms(boxes, scores, 0.1, merge_iou=0.7, clusters=clusters)
    assert [c.tolist() for c in clusters] == [[0], [2]]


def test_non_finite_points_are_dropped_with_a_warning():
    points = np.array([[1, 2, 0, 0.5], [np.nan, 0, 0, 0], [1, np.inf, 0, 0]], np.float32)
    with pytest.warns(UserWarning, match="dropped 2 points"):
        assert len(finite_points(points, "frame 000001")) == 1


def test_empty_cloud_gives_no_voxels():
    v = voxelize(np.zeros((0, 4), np.float32), PAPER)
    assert v["features"].shape == (0, 45, 7)
    v = voxelize(np.array([[-5, 0, 0, 1]], np.float32), PAPER)       # behind: out of range
    assert len(v["coords"]) == 0


@pytest.mark.parametrize("config", [PAPER, VAN_TRUCK], ids=["paper", "van and truck sizes"])
def test_grid_local_targets_equal_the_all_pairs_reference(sample, config):
    """Looking only at anchors within reach (of the largest anchor) gives the same labels as the IoU of all pairs."""
    grid = make_anchors(config)
    flat = grid.reshape(-1, 7)
    for frame in sample.ids("sample"):
        boxes, ignored = ground_truth(sample.labels(frame), sample.calib(frame), config)
        labels, residuals = assign_targets(grid, boxes, ignored, config)
        iou = kitti.bev_iou(flat[:, [0, 1, 3, 4, 6]], boxes[:, [0, 1, 3, 4, 6]])
        reference = np.full(len(flat), NEGATIVE)
        reference[iou.max(1) >= 0.35] = IGNORE
        pos = np.where(ignored[None], -1, iou)
        positive = pos.max(1) > 0.5
        for g in np.nonzero(iou.max(0) > 0)[0]:
            best = iou[:, g] >= iou[:, g].max() - 1e-6
            turn = np.abs(yaw_residual(boxes[g, 6], flat[:, 6]))
            nearest = turn <= turn[best].min() + 1e-6
            reference[best & (ignored[g] | ~nearest) & (reference == NEGATIVE)] = IGNORE
            if not ignored[g]:
                positive |= best & nearest
        reference[positive] = POSITIVE
        assert np.array_equal(labels, reference), frame


def _labels_and_iou(box, ignored=False):
    grid = make_anchors(PAPER)
    labels, _ = assign_targets(grid, box[None], np.array([ignored]), PAPER)
    iou = kitti.bev_iou(grid.reshape(-1, 7)[:, [0, 1, 3, 4, 6]], box[None, [0, 1, 3, 4, 6]])[:, 0]
    return labels, iou


@pytest.mark.parametrize("name, size, yaw, ties, on_cell", [("Pedestrian", (0.8, 0.6, 1.7), 0.3, 5, False),
                                                            ("Cyclist", (1.76, 0.6, 1.7), 0.1, 2, False),
                                                            ("Car", (3.9, 1.6, 1.5), np.pi / 4, 2, True)])
def test_tied_best_anchors_of_the_nearest_yaw_are_positive_the_others_ignored(name, size, yaw, ties, on_cell):
    """Every anchor at a box's best BEV IoU is positive if its yaw is the nearest to the box's
    (modulo pi), else ignored, never negative: a pedestrian lies whole in many 3.5 x 1.5 anchors
    of both yaws, a cyclist in a few, a car at 45 degrees on an anchor cell ties its 0 and 90
    degree anchors (equally near: both positive)."""
    rng = np.random.default_rng(3)
    grid = make_anchors(PAPER).reshape(-1, 7)
    for _ in range(5):
        centre = grid[rng.integers(len(grid)), :2] if on_cell else [rng.uniform(10, 60), rng.uniform(-30, 30)]
        box = np.array([*centre, -0.8, *size, yaw])
        labels, iou = _labels_and_iou(box)
        tied = iou >= iou.max() - 1e-6
        turn = np.abs(yaw_residual(yaw, grid[:, 6]))
        nearest = turn <= turn[tied].min() + 1e-6
        assert (tied & nearest).sum() >= ties, name
        assert np.all(labels[tied & nearest] == POSITIVE), name
        assert np.all(labels[tied & ~nearest] == IGNORE), name
        if yaw == np.pi / 4:
            assert np.all(nearest[tied]), name


def test_tied_best_anchors_of_an_ignored_class_are_ignored_not_negative():
    """A Person_sitting (best IoU about 0.09, under negative_iou) is never a negative example."""
    box = np.array([20.13, 3.07, -0.8, 0.8, 0.6, 1.2, 0.0])
    labels, iou = _labels_and_iou(box, ignored=True)
    tied = iou >= iou.max() - 1e-6
    assert iou.max() < 0.35 and tied.sum() > 1
    assert np.all(labels[tied] == IGNORE)
    assert not np.any(labels == POSITIVE)


def test_a_box_without_lidar_points_is_ignored_never_positive(sample, sample_root, synth_root):
    """The car of sample frame 000003 holds 674 points; the same box 12 m to its side holds none
    (counted here point by point). Its anchors are then ignored (neither positive over empty
    space nor negative), the real car keeps its positives; `example` applies the same rule."""
    from voxelnet_keras.data import unseen
    source = FrameSource(sample_root, PAPER)
    f = read_frame(source.data, "000003")
    points, calib = f.points, f.calib
    boxes, ignored = ground_truth(sample.labels("000003"), calib, PAPER)
    phantom = boxes[0].copy()
    phantom[1] += 12.0
    boxes = np.vstack([boxes, phantom])

    def inside(box):                                    # point by point, in the box's own frame
        c, s = np.cos(box[6]), np.sin(box[6])
        return sum(abs((p[0] - box[0]) * c + (p[1] - box[1]) * s) <= box[3] / 2
                   and abs(-(p[0] - box[0]) * s + (p[1] - box[1]) * c) <= box[4] / 2
                   and abs(p[2] - box[2]) <= box[5] / 2 for p in points)
    assert [inside(b) for b in boxes] == [674, 0]
    members = kitti.points_in_lidar_boxes(points, boxes)
    assert unseen(members, PAPER).tolist() == [False, True]
    labels, _ = assign_targets(source.anchors, boxes, ignored | unseen(members, PAPER), PAPER)
    iou = np.array([bev_iou(lidar_bev_rects(source.anchors.reshape(-1, 7)), lidar_bev_rects(b[None]))[:, 0] for b in boxes])
    assert np.all(labels[iou[1] > 0.35] == IGNORE) and np.all(labels[iou[1] >= iou[1].max() - 1e-6] == IGNORE)
    assert np.any(labels[iou[0] > 0.5] == POSITIVE)
    # the training examples: a synthetic frame's objects without points have no positive anchor
    synth_source = FrameSource(synth_root, PAPER)
    hidden = 0
    for frame in synth_source.data.ids("all"):
        f = read_frame(synth_source.data, frame)
        pts, calib = f.points, f.calib
        boxes, ignored = ground_truth(synth_source.data.labels(frame), calib, PAPER)
        empty = unseen(kitti.points_in_lidar_boxes(pts, boxes), PAPER)
        expected, _ = assign_targets(synth_source.anchors, boxes, ignored | empty, PAPER)
        np.testing.assert_array_equal(synth_source.example(frame)["labels"], expected)
        hidden += empty.sum()
    assert hidden > 0, "no synthetic object without points: the rule went untested"


def test_a_misspelt_config_key_is_an_error_naming_the_nearest(tmp_path):
    from voxelnet_keras.config import load_config
    for override, needle in (({"train": {"lr_drop": 3}}, "'train.lr_drop'; did you mean 'train.lr_drop_epoch'"),
                             ({"trian": {}}, "'trian'; did you mean 'train'")):
        path = tmp_path / "typo.json"
        path.write_text(json.dumps({"base": "small", **override}))
        with pytest.raises(ValueError, match=re.escape(needle)):
            load_config(path)
    for name in ("paper", "small", "demo", "demo_fit"):                  # the built-in ones are all valid
        assert load_config(name)["train"]["optimizer"] in ("sgd", "adam", "adamw")


def test_nms_with_the_circle_test_equals_plain_greedy_nms():
    """The circumscribed-circle shortcut changes nothing: the same boxes (and box-voting clusters)
    as greedy NMS over every pair, on 400 random boxes crowded enough to overlap."""
    rng = np.random.default_rng(5)
    boxes = np.column_stack([rng.uniform(0, 30, 400), rng.uniform(-15, 15, 400), np.full(400, -1.0),
                             rng.uniform(0.5, 5, 400), rng.uniform(0.5, 2, 400), np.full(400, 1.5),
                             rng.uniform(-np.pi, np.pi, 400)])
    scores = rng.uniform(size=400)
    iou = kitti.bev_iou(boxes[:, [0, 1, 3, 4, 6]], boxes[:, [0, 1, 3, 4, 6]])
    order, alive, reference, members = np.argsort(-scores, kind="stable"), np.ones(400, bool), [], []
    for k in order:
        if alive[k]:
            reference.append(k)
            members.append([k] + [j for j in order if alive[j] and j != k and iou[k, j] >= 0.5])
            alive &= iou[k] <= 0.1
    clusters = []
    assert rotated_nms(boxes, scores, 0.1, merge_iou=0.5, clusters=clusters).tolist() == reference
    assert [c.tolist() for c in clusters] == members
    assert rotated_nms(boxes, scores, 0.1).tolist() == reference
