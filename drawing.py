"""The fusion's pictures: the projected 3D boxes on the camera image, and the bird's-eye view."""
from pathlib import Path

import numpy as np

import kitti


def draw_image(image, detections, calib, path):
    import cv2
    canvas = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    for d in detections:
        if d["box2d"] is None:
            continue
        segments, valid = kitti.geometry.near_clipped_edges(kitti.box3d_corners(np.array([d["camera_box"]])))
        uv = calib.rect_to_image(segments[0][valid[0]].reshape(-1, 3)).reshape(-1, 2, 2)
        colour = (0, 220, 0) if d["class"] else (0, 160, 255)
        for a, b in np.clip(uv, -10000, 10000).astype(int):      # edges cut at the near plane, as the 2D box
            cv2.line(canvas, tuple(a), tuple(b), colour, 2, cv2.LINE_AA)
        label = f"{d['class']} {d['probability']:.2f}" if d["class"] else "unclassified"
        x1, y1 = int(d["box2d"][0]), max(int(d["box2d"][1]) - 4, 10)
        cv2.putText(canvas, label, (x1, y1), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    _write_png(path, canvas)


def draw_bev(points, detections, config, path, scale=10):
    import cv2
    r = config["point_range"]
    height, width = int((r["x"][1] - r["x"][0]) * scale), int((r["y"][1] - r["y"][0]) * scale)
    canvas = np.zeros((height, width, 3), np.uint8)
    row = (r["x"][1] - points[:, 0]) * scale
    col = (r["y"][1] - points[:, 1]) * scale
    ok = (row >= 0) & (row < height) & (col >= 0) & (col < width)
    canvas[row[ok].astype(int), col[ok].astype(int)] = (200, 200, 200)
    for d in detections:
        corners = kitti.iou.rect_corners(np.array(d["lidar_box"])[[0, 1, 3, 4, 6]][None])[0]
        poly = np.stack([(r["y"][1] - corners[:, 1]) * scale, (r["x"][1] - corners[:, 0]) * scale], -1).astype(np.int32)
        colour = (0, 220, 0) if d["class"] else (0, 160, 255)
        cv2.polylines(canvas, [poly], True, colour, 2, cv2.LINE_AA)
        if d["class"]:
            cv2.putText(canvas, d["class"], tuple(poly[0]), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    _write_png(path, canvas)


def _write_png(path, bgr):
    import cv2
    ok, data = cv2.imencode(".png", bgr)
    tmp = Path(path).with_name(f".{Path(path).name}.tmp")
    tmp.write_bytes(data.tobytes())
    tmp.replace(path)
