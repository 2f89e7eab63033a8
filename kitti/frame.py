"""One frame as every command takes it: the points in the camera's view, the calibration, the
image (or only its shape) and the labels. The one place a Velodyne cloud is read and cropped to
image_2's view (paper 2.1: "only the points inside the field of view of the camera")."""
import dataclasses
import time

import numpy as np

from .calib import Calibration
from .geometry import fov_mask
from .io import Object3D, finite_points


@dataclasses.dataclass(frozen=True)
class Frame:
    id: str
    points: np.ndarray               # (N, 4) finite, in front of the camera and inside image_2
    calib: Calibration
    image_shape: tuple               # (H, W) of image_2
    image: np.ndarray | None = None  # RGB, when it was read
    labels: list[Object3D] | None = None


def camera_view(points, calib, image_shape, where="the cloud"):
    """The finite points of a whole Velodyne cloud (N, 4) that image_2 sees."""
    points = finite_points(np.asarray(points), where)
    return points[fov_mask(points, calib, image_shape)]


def in_memory_frame(points, image, calib, frame_id="in memory"):
    """A frame from a cloud, an RGB image and a kitti.Calibration already in memory."""
    return Frame(frame_id, camera_view(points, calib, image.shape[:2], f"frame {frame_id}"), calib,
                 tuple(image.shape[:2]), image)


def read_frame(data, frame_id, image=False, labels=False, timing=None):
    """Frame `frame_id` of a kitti.Dataset: the calibration parsed once, the image decoded only
    with `image` (else its shape from the PNG header), the labels with `labels` (none where the
    frame has no label file). `timing` gets the seconds of reading ("load") and cropping ("fov")."""
    timing = {} if timing is None else timing
    t = time.perf_counter()
    calib = data.calib(frame_id)
    picture = data.image(frame_id) if image else None
    shape = tuple(picture.shape[:2]) if image else data.image_shape(frame_id)
    cloud = data.velodyne(frame_id)
    objects = (data.labels(frame_id) if data.has_labels(frame_id) else []) if labels else None
    timing["load"] = time.perf_counter() - t
    t = time.perf_counter()
    points = camera_view(cloud, calib, shape, f"frame {frame_id}")
    timing["fov"] = time.perf_counter() - t
    return Frame(frame_id, points, calib, shape, picture, objects)
