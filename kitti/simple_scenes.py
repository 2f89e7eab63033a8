"""The simple synthetic scenes (`kitti.synth --scenes simple`): one rigid template a class on flat ground.

Every object is its class's fixed parts scaled by the class mean times U(0.9, 1.1), at 6-45 m in the
camera's view, facing one of four axes plus N(0, 0.3 rad), one reflectance for all its parts; box
buildings along both sides, thin poles, one or two far unlabelled cars (DontCare). The fusion demo
trains on these (its figures were measured on them); `kitti.streets` makes the default scenes.
"""
import numpy as np

from .bodies import add_parts
from .geometry import box2d_from_corners, box3d_corners, lidar_to_camera_boxes
from .io import Object3D

SENSOR_HEIGHT = 1.73           # the Velodyne sits this far above the road (LiDAR z of the ground)
# Mean (h, w, l) in metres, from KITTI's label statistics, and the parts of each class as
# (x0, x1, y0, y1, z0, z1) fractions of the box (x along l, y along w, z up from the bottom).
CLASSES = {
    "Car": ((1.53, 1.63, 3.88), [((0, 1, 0, 1, 0.12, 0.55), "paint"), ((0.2, 0.75, 0.05, 0.95, 0.55, 1), "glass"),
                                 ((0.08, 0.25, 0, 1, 0, 0.25), "tyre"), ((0.75, 0.92, 0, 1, 0, 0.25), "tyre")]),
    "Van": ((2.21, 1.90, 5.08), [((0, 1, 0, 1, 0.1, 0.92), "paint"), ((0.78, 1, 0.05, 0.95, 0.55, 0.9), "glass"),
                                 ((0.1, 0.22, 0, 1, 0, 0.2), "tyre"), ((0.78, 0.9, 0, 1, 0, 0.2), "tyre")]),
    "Truck": ((3.25, 2.59, 10.11), [((0, 0.76, 0, 1, 0.12, 1), "cargo"), ((0.8, 1, 0.02, 0.98, 0.12, 0.8), "paint"),
                                    ((0.82, 1, 0.05, 0.95, 0.8, 0.78), "glass"), ((0.05, 0.7, 0, 1, 0, 0.12), "tyre"),
                                    ((0.8, 0.95, 0, 1, 0, 0.12), "tyre")]),
    "Pedestrian": ((1.76, 0.66, 0.84), [((0.3, 0.7, 0.1, 0.45, 0, 0.48), "trousers"), ((0.3, 0.7, 0.55, 0.9, 0, 0.48), "trousers"),
                                        ((0.25, 0.75, 0.05, 0.95, 0.48, 0.86), "shirt"), ((0.35, 0.65, 0.3, 0.7, 0.86, 1), "skin")]),
    "Cyclist": ((1.74, 0.60, 1.76), [((0, 0.35, 0.42, 0.58, 0, 0.38), "tyre"), ((0.65, 1, 0.42, 0.58, 0, 0.38), "tyre"),
                                     ((0.2, 0.8, 0.45, 0.55, 0.3, 0.5), "frame"), ((0.3, 0.65, 0.15, 0.85, 0.5, 0.85), "shirt"),
                                     ((0.38, 0.58, 0.3, 0.7, 0.85, 1), "skin")]),
}
CLASS_NAMES = list(CLASSES)
FIXED_COLOURS = {"glass": (40, 50, 60), "tyre": (20, 20, 20), "skin": (210, 160, 130), "frame": (60, 60, 70)}


def sample_objects(rng, scene, n_extra):
    """Place one object of every class plus `n_extra` more, in the camera's view, apart."""
    names = CLASS_NAMES + list(rng.choice(CLASS_NAMES, n_extra, p=[0.4, 0.15, 0.1, 0.2, 0.15]))
    objects = []
    for name in names:
        (h, w, l), parts = CLASSES[name]
        size = np.array([l, w, h]) * rng.uniform(0.9, 1.1, 3)
        for _ in range(50):
            distance = rng.uniform(6, 45)
            bearing = rng.uniform(-0.55, 0.55) * (0.6 if distance < 12 else 1)
            x, y = distance * np.cos(bearing), distance * np.sin(bearing)
            yaw = rng.choice([0, np.pi / 2, np.pi, -np.pi / 2]) + rng.normal(0, 0.3) if name != "Pedestrian" \
                else rng.uniform(-np.pi, np.pi)
            radius = np.hypot(size[0], size[1]) / 2
            if all(np.hypot(x - ox, y - oy) > radius + orad + 0.5 for ox, oy, orad, *_ in objects):
                break
        else:
            continue
        objects.append((x, y, radius, name, size, yaw))
        base = {"paint": rng.integers(30, 230, 3), "cargo": rng.integers(120, 250, 3),
                "shirt": rng.integers(20, 250, 3), "trousers": rng.integers(10, 120, 3)}
        reflectance = rng.uniform(0.1, 0.9)
        add_parts(scene, x, y, -SENSOR_HEIGHT, size, yaw, parts, {**FIXED_COLOURS, **base},
                  {material: reflectance for _, material in parts}, len(objects) - 1)
    return [(name, np.array([x, y, -SENSOR_HEIGHT + size[2] / 2, *size, yaw]), "template")
            for x, y, _, name, size, yaw in objects]


def sample_clutter(rng, scene, calib, image_shape):
    """One or two far, unlabelled vehicles: KITTI marks such regions DontCare (2D box only)."""
    labels = []
    for _ in range(rng.integers(1, 3)):
        distance, bearing = rng.uniform(55, 75), rng.uniform(-0.3, 0.3)
        size = np.array([4.0, 1.7, 1.6])
        x, y = distance * np.cos(bearing), distance * np.sin(bearing)
        scene.add((x, y, -SENSOR_HEIGHT + size[2] / 2), size, rng.uniform(-np.pi, np.pi),
                  rng.integers(30, 230, 3), 0.5, -1, "paint")
        box = lidar_to_camera_boxes(np.array([[x, y, -SENSOR_HEIGHT + size[2] / 2, *size, 0.0]]), calib)
        x1, y1, x2, y2 = box2d_from_corners(box3d_corners(box), calib, image_shape)[0]
        labels.append(Object3D("DontCare", -1, -1, -10, (x1, y1, x2, y2), -1, -1, -1, -1000, -1000, -1000, -10))
    return labels


def sample_background(rng, scene):
    """Buildings along both sides of the road and poles."""
    for side in (-1, 1):
        x = rng.uniform(-30, 0)
        while x < 80:
            length, depth, height = rng.uniform(8, 25), rng.uniform(5, 10), rng.uniform(4, 14)
            offset = rng.uniform(9, 16)
            scene.add((x + length / 2, side * (offset + depth / 2), -SENSOR_HEIGHT + height / 2),
                      (length, depth, height), 0.0, rng.integers(90, 200, 3), rng.uniform(0.05, 0.4), -1, "wall")
            x += length + rng.uniform(1, 6)
    for _ in range(rng.integers(3, 8)):
        scene.add((rng.uniform(5, 60), rng.choice([-1, 1]) * rng.uniform(6.5, 8.5), -SENSOR_HEIGHT + 2.5),
                  (0.2, 0.2, 5.0), 0.0, (120, 120, 120), 0.6, -1, "metal")


def layout(rng, scene, calib, image_shape, held_out=False):
    """The scene's labelled objects [(class, LiDAR box, body)] and DontCare labels; `held_out` changes
    nothing here (one template a class)."""
    objects = sample_objects(rng, scene, int(rng.integers(1, 6)))
    dont_care = sample_clutter(rng, scene, calib, image_shape)
    sample_background(rng, scene)
    return objects, dont_care
