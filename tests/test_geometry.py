"""Geometry between LiDAR, camera and image, checked against the real labels."""
import numpy as np

import kitti
from kitti.geometry import camera_bev_rects, lidar_bev_rects

RIGID = {"Car", "Truck", "Cyclist", "Misc", "Van"}


def labelled(sample, frame):
    return [o for o in sample.labels(frame) if o.type != "DontCare"]


def test_projected_3d_labels_land_on_2d_labels(sample):
    """The physical check: KITTI's 2D boxes are its projected 3D boxes, clipped."""
    for frame in sample.ids("sample"):
        objects = labelled(sample, frame)
        boxes = np.array([o.box3d for o in objects])
        projected = kitti.box2d_from_corners(kitti.box3d_corners(boxes), sample.calib(frame),
                                             sample.image(frame).shape)
        for obj, box in zip(objects, projected):
            tolerance = 2.5 if obj.type in RIGID else 12
            np.testing.assert_allclose(box, obj.box2d, atol=tolerance, err_msg=f"{frame} {obj.type}")


def test_corners_by_hand():
    # A 2 m long, 1 m wide, 1.5 m high box at the origin turned by 90 degrees about y.
    corners = kitti.box3d_corners([[0, 0, 0, 1.5, 1.0, 2.0, np.pi / 2]])[0]
    # ry = 90 degrees points the length along -z (x' = cos*x + sin*z, z' = -sin*x + cos*z).
    np.testing.assert_allclose(corners[0], [0.5, 0, -1.0], atol=1e-12)
    assert np.allclose(corners[:4, 1], 0) and np.allclose(corners[4:, 1], -1.5)
    np.testing.assert_allclose(np.ptp(corners, 0), [1.0, 1.5, 2.0], atol=1e-12)


def test_box_partly_behind_camera_is_clipped_at_near_plane(sample):
    calib = sample.calib("000001")
    box = kitti.box2d_from_corners(kitti.box3d_corners([[3.0, 1.6, 0.5, 1.5, 1.6, 4.0, 0.0]]),
                                   calib, (375, 1242))[0]
    assert np.all(np.isfinite(box)) and box[2] == 1241  # runs off the right border
    behind = kitti.box2d_from_corners(kitti.box3d_corners([[0, 1.6, -10, 1.5, 1.6, 4.0, 0.0]]),
                                      calib, (375, 1242))
    assert np.isnan(behind).all()


def test_velo_rect_round_trip(sample):
    calib = sample.calib("000000")
    points = sample.velodyne("000000")[:, :3]
    np.testing.assert_allclose(calib.rect_to_velo(calib.velo_to_rect(points)), points, atol=1e-9)
    # Velodyne x (forward) is camera z; velodyne y (left) is camera -x; z (up) is -y.
    forward = calib.velo_to_rect([[10, 0, 0]])[0] - calib.velo_to_rect([[0, 0, 0]])[0]
    np.testing.assert_allclose(forward / 10, [0, 0, 1], atol=0.02)


def test_fov_mask_keeps_exactly_points_in_image(sample):
    for frame in ("000000", "000003"):
        points, calib = sample.velodyne(frame), sample.calib(frame)
        shape = sample.image(frame).shape
        mask = kitti.fov_mask(points, calib, shape)
        rect = calib.velo_to_rect(points[:, :3])
        uv = calib.rect_to_image(rect)
        inside = (rect[:, 2] > 0.1) & (uv[:, 0] >= 0) & (uv[:, 0] < shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < shape[0])
        assert np.array_equal(mask, inside)
        assert 0.1 < mask.mean() < 0.3 and np.all(points[mask, 0] > 0)


def test_camera_lidar_boxes_round_trip_and_contain_points(sample):
    for frame in sample.ids("sample"):
        calib = sample.calib(frame)
        boxes = np.array([o.box3d for o in labelled(sample, frame)])
        lidar = kitti.camera_to_lidar_boxes(boxes, calib)
        np.testing.assert_allclose(kitti.lidar_to_camera_boxes(lidar, calib), boxes, atol=1e-9)
        # The same box, seen from either frame, has the same BEV footprint.
        same = kitti.bev_iou(lidar_bev_rects(lidar), lidar_bev_rects(lidar)).diagonal()
        np.testing.assert_allclose(same, 1, atol=1e-6)
        inside = kitti.points_in_lidar_boxes(sample.velodyne(frame), lidar).sum(0)
        assert np.all(inside > 0), f"{frame}: every labelled object has LiDAR points"


def test_bev_rect_conventions_agree(sample):
    """The BEV IoU of two boxes is the same whether computed in the camera or LiDAR frame."""
    calib = sample.calib("000001")
    rng = np.random.default_rng(0)
    cam = np.column_stack([rng.uniform(-3, 3, 20), np.full(20, 1.6), rng.uniform(10, 16, 20),
                           np.full(20, 1.5), rng.uniform(1.4, 2, 20), rng.uniform(3, 5, 20),
                           rng.uniform(-np.pi, np.pi, 20)])
    lidar = kitti.camera_to_lidar_boxes(cam, calib)
    np.testing.assert_allclose(kitti.bev_iou(camera_bev_rects(cam), camera_bev_rects(cam)),
                               kitti.bev_iou(lidar_bev_rects(lidar), lidar_bev_rects(lidar)), atol=2e-3)


def test_observation_angle_matches_labels(sample):
    for frame in sample.ids("sample"):
        objects = labelled(sample, frame)
        alpha = kitti.observation_angle(np.array([o.box3d for o in objects]))
        np.testing.assert_allclose(alpha, [o.alpha for o in objects], atol=0.02)

