"""One frame's detected 3D boxes, projected into the image once: what the detector hands on, what
predict writes and what fusion crops, classifies and draws."""
import dataclasses

import numpy as np

from .geometry import (box2d_from_edges, box3d_corners, camera_to_lidar_boxes, lidar_to_camera_boxes,
                       observation_angle, projected_edges)
from .io import Object3D


@dataclasses.dataclass(frozen=True)
class Detections:
    lidar: np.ndarray       # (N, 7) x, y, z, l, w, h, yaw: box centre in the Velodyne frame
    camera: np.ndarray      # (N, 7) x, y, z, h, w, l, ry: bottom centre in the rectified camera frame
    box2d: np.ndarray       # (N, 4) x1, y1, x2, y2 clipped to the image; NaN for a box behind the camera
    alpha: np.ndarray       # (N,) observation angle
    score: np.ndarray       # (N,) the detector's
    edges: np.ndarray       # (N, 12, 2, 2) the box's edges in image_2 (pixels), cut at the near plane
    edge_shown: np.ndarray  # (N, 12) bool: the edge is at least partly in front of the near plane

    @classmethod
    def project(cls, lidar, score, calib, image_shape):
        """LiDAR boxes and their scores -> camera boxes, their edges in the image (near plane cut),
        image-clipped 2D boxes, alpha: the one projection the crops, results and pictures share."""
        lidar = np.asarray(lidar, np.float64).reshape(-1, 7)
        camera = lidar_to_camera_boxes(lidar, calib)
        edges, shown = projected_edges(box3d_corners(camera), calib)
        return cls(lidar, camera, box2d_from_edges(edges, shown, image_shape), observation_angle(camera),
                   np.asarray(score, np.float64).reshape(-1), edges, shown)

    @classmethod
    def of_labels(cls, objects, calib, image_shape):
        """A frame's labels (not DontCare) as boxes to draw beside the detections, score 1."""
        camera = np.array([o.box3d for o in objects if o.type != "DontCare"], np.float64).reshape(-1, 7)
        return cls.project(camera_to_lidar_boxes(camera, calib), np.ones(len(camera)), calib, image_shape)

    def __len__(self):
        return len(self.score)

    @property
    def in_image(self):
        """bool (N,): the box projects onto at least a pixel of the image (a box behind the camera or
        wholly beside its view does not)."""
        with np.errstate(invalid="ignore"):
            return (self.box2d[:, 2] - self.box2d[:, 0] >= 1) & (self.box2d[:, 3] - self.box2d[:, 1] >= 1)

    def objects(self, types="Object", scores=None):
        """KITTI result lines of the boxes in the image: `types` one name or one per box, `scores`
        per box (default: the detector's)."""
        types = [types] * len(self) if isinstance(types, str) else list(types)
        scores = self.score if scores is None else np.asarray(scores, np.float64)
        objects = []
        for k in np.flatnonzero(self.in_image):
            x, y, z, h, w, l, ry = map(float, self.camera[k])
            objects.append(Object3D(types[k], 0.0, 0, float(self.alpha[k]), tuple(map(float, self.box2d[k])),
                                    h, w, l, x, y, z, ry, float(scores[k])))
        return objects
