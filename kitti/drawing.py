"""The fusion's pictures: the projected 3D boxes on the camera image, and the bird's-eye view
(points, boxes with their heading, a range grid and the camera's field of view). Boxes come as
kitti.Detections, projected once (`Detections.project`), with each box's class (None: not
classified) and probability; `truth` (`Detections.of_labels`) is drawn beside them in magenta.
Each returns the picture (RGB); the caller writes it (kitti.io.write_png_atomic)."""
import numpy as np

import kitti

CLASSIFIED, UNCLASSIFIED, TRUTH = (0, 220, 0), (255, 160, 0), (255, 0, 255)     # RGB, as the images
GRID_METRES = 10


def _colour(name):
    return CLASSIFIED if name else UNCLASSIFIED


def _draw_edges(canvas, edges, shown, colour):
    """A box's projected edges (`Detections.edges`), those in front of the near plane."""
    import cv2
    for a, b in np.clip(edges[shown], -10000, 10000).astype(int):
        cv2.line(canvas, tuple(a), tuple(b), colour, 2, cv2.LINE_AA)


def image_picture(image, detections, classes, probabilities, truth=None):
    """The camera image with the boxes' edges and their class (RGB, as `image`)."""
    import cv2
    canvas = image.copy()
    if truth is not None:
        for edges, shown in zip(truth.edges, truth.edge_shown):
            _draw_edges(canvas, edges, shown, TRUTH)
    for k in np.flatnonzero(detections.in_image):
        name, colour = classes[k], _colour(classes[k])
        _draw_edges(canvas, detections.edges[k], detections.edge_shown[k], colour)
        label = f"{name} {probabilities[k]:.2f}" if name else "unclassified"
        x1, y1 = int(detections.box2d[k, 0]), max(int(detections.box2d[k, 1]) - 4, 10)
        cv2.putText(canvas, label, (x1, y1), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    return canvas


def bev_picture(points, detections, classes, config, calib=None, image_shape=None, truth=None, scale=10):
    """Bird's-eye view of the detection range, x (forward) up the picture, y (left) to the left (RGB)."""
    import cv2
    r = config["point_range"]
    height, width = int((r["x"][1] - r["x"][0]) * scale), int((r["y"][1] - r["y"][0]) * scale)
    to_pixels = lambda xy: np.stack([(r["y"][1] - xy[..., 1]) * scale, (r["x"][1] - xy[..., 0]) * scale], -1)
    canvas = np.zeros((height, width, 3), np.uint8)
    origin = tuple(to_pixels(np.zeros(2)).astype(int))
    for metres in range(GRID_METRES, int(max(r["x"][1], abs(r["y"][0]), r["y"][1]) * 1.5), GRID_METRES):
        cv2.circle(canvas, origin, metres * scale, (60, 60, 60), 1)               # range rings
        label_at = to_pixels(np.array([metres, 0.0])).astype(int)
        if 0 <= label_at[1] < height:
            cv2.putText(canvas, f"{metres} m", (label_at[0] + 3, label_at[1] - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        (120, 120, 120), 1, cv2.LINE_AA)
    if calib is not None and image_shape is not None:                          # the camera's field of view
        for u in (0, image_shape[1] - 1):
            ray = calib.rect_to_velo(np.array([[(u - calib.P2[0, 2]) / calib.P2[0, 0] * 100, 0, 100.0]]))[0]
            cv2.line(canvas, origin, tuple(to_pixels(ray[:2]).astype(int)), (0, 90, 90), 1)
    row, col = (r["x"][1] - points[:, 0]) * scale, (r["y"][1] - points[:, 1]) * scale
    ok = (row >= 0) & (row < height) & (col >= 0) & (col < width)
    canvas[row[ok].astype(int), col[ok].astype(int)] = (200, 200, 200)
    boxes = [(box, TRUTH, None) for box in (() if truth is None else truth.lidar)]
    boxes += [(box, _colour(name), name) for box, name in zip(detections.lidar, classes)]
    for box, colour, name in boxes:
        corners = kitti.iou.rect_corners(box[[0, 1, 3, 4, 6]][None])[0]
        poly = to_pixels(corners).astype(np.int32)
        cv2.polylines(canvas, [poly], True, colour, 2, cv2.LINE_AA)
        front = box[:2] + box[3] / 2 * np.array([np.cos(box[6]), np.sin(box[6])])   # the heading
        cv2.line(canvas, tuple(to_pixels(box[:2]).astype(int)), tuple(to_pixels(front).astype(int)), colour, 1,
                 cv2.LINE_AA)
        if name:
            cv2.putText(canvas, name, tuple(poly[0]), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
    return canvas
