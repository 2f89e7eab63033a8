"""tools.real_frames' counts on a real frame, against boxes placed by hand."""
import numpy as np

import kitti
from tools.real_frames import frame_counts
from voxelnet_keras.config import load_config


def test_counts_of_found_objects_and_false_boxes(sample):
    """Frame 000001's labelled objects: those inside the demo grid found exactly, one of them moved by a
    quarter of its length (found at 0.5, not at 0.7), and a stray box 30 m to the side: one false box."""
    config = load_config("demo")
    frame = "000001"
    labels, calib, shape = sample.labels(frame), sample.calib(frame), sample.image_shape(frame)
    from kitti.eval import PAPER
    objects = [o for o in labels if o.type in PAPER]
    boxes = kitti.camera_to_lidar_boxes(np.array([o.box3d for o in objects]), calib)
    r = config["point_range"]
    inside = (boxes[:, 0] < r["x"][1]) & (np.abs(boxes[:, 1]) < r["y"][1])
    assert 0 < inside.sum() < len(boxes)                       # the truck of 000001 lies beyond the 51.2 m grid
    found = boxes[inside].copy()
    found[0, 0] += found[0, 3] / 4 * np.cos(found[0, 6])      # a quarter of its length along its heading:
    found[0, 1] += found[0, 3] / 4 * np.sin(found[0, 6])      # BEV IoU (3/4) / (5/4) = 0.6
    stray = boxes[:1].copy()
    stray[0, 1] += 30
    detections = kitti.Detections.project(np.concatenate([found, stray]), np.ones(len(found) + 1), calib, shape)
    counts = frame_counts(labels, detections, calib, config)
    cars = int(sum(o.type == "Car" for o, ok in zip(objects, inside) if ok))
    assert counts["objects"] == inside.sum() and counts["cars"] == cars
    assert counts["found_0.5"] == inside.sum() and counts["found_0.7"] == inside.sum() - 1
    assert counts["false"] == 1 and counts["boxes"] == len(found) + 1
