"""Synthetic KITTI: ray-cast LiDAR and rendered camera images of simple street scenes.

`python -m kitti.synth --out DIR --frames N --seed S` writes a complete KITTI layout
(training/{velodyne,image_2,calib,label_2}, ImageSets/{train,val}.txt), so the detector,
the classifier and the fusion can be trained and shown without the real dataset.

One scene feeds both sensors: every object is a few oriented boxes ("parts") in the
LiDAR frame; a Velodyne HDL-64E (64 beams from +2 to -24.8 degrees, a full turn) and
the image_2 camera of a real KITTI calibration cast rays into the same parts. Labels
come from the scene: the 2D box is the projected 3D box clipped to the image (as
KITTI's are), truncation from that clipping, occlusion from the render's depth buffer.
"""
import os
from pathlib import Path

import numpy as np

from .calib import Calibration
from .geometry import box2d_from_corners, box3d_corners, lidar_to_camera_boxes, observation_angle
from .io import Object3D, write_bytes_atomic, write_labels, write_png_atomic, write_text_atomic

# The calibration of KITTI training frames 000001-000005 (image 1242 x 375).
CALIB_TEXT = """\
P0: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P1: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
P2: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
P3: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
R0_rect: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
Tr_velo_to_cam: 7.533745e-03 -9.999714e-01 -6.166020e-04 -4.069766e-03 1.480249e-02 7.280733e-04 -9.998902e-01 -7.631618e-02 9.998621e-01 7.523790e-03 1.480755e-02 -2.717806e-01
Tr_imu_to_velo: 9.999976e-01 7.553071e-04 -2.035826e-03 -8.086759e-01 -7.854027e-04 9.998898e-01 -1.482298e-02 3.195559e-01 2.024406e-03 1.482454e-02 9.998881e-01 -7.997231e-01
"""
IMAGE_SHAPE = (375, 1242)
SENSOR_HEIGHT = 1.73           # the Velodyne sits this far above the road (LiDAR z of the ground)
BEAMS = np.linspace(2.0, -24.8, 64)
AZIMUTH_STEPS = 1800           # 0.2 degree steps, a full turn
MAX_RANGE = 120.0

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
GROUND_COLOUR = np.array([95, 95, 100], dtype=np.float32)
SKY_COLOUR = np.array([170, 200, 235], dtype=np.float32)
LIGHT = np.array([0.4, 0.3, 0.87]) / np.linalg.norm([0.4, 0.3, 0.87])


def calibration():
    values = {k.strip(): np.array(v.split(), float) for k, v in
              (line.split(":", 1) for line in CALIB_TEXT.splitlines())}
    return Calibration(values["P2"], values["R0_rect"], values["Tr_velo_to_cam"])


class Scene:
    """Oriented boxes in the LiDAR frame: centre (B, 3), half size (B, 3), yaw (B,), colour, owner."""

    def __init__(self):
        self.centre, self.half, self.yaw, self.colour, self.reflect, self.owner = [], [], [], [], [], []

    def add(self, centre, size, yaw, colour, reflectance, owner):
        self.centre.append(centre); self.half.append(np.asarray(size) / 2); self.yaw.append(yaw)
        self.colour.append(colour); self.reflect.append(reflectance); self.owner.append(owner)

    def arrays(self):
        return (np.array(self.centre, np.float32), np.array(self.half, np.float32),
                np.array(self.yaw, np.float32), np.array(self.colour, np.float32),
                np.array(self.reflect, np.float32), np.array(self.owner))

    def cast(self, origin, dirs):
        """First hit of every ray: distance, normal, part index (-1 ground, -2 nothing), and
        the (ray, part) pairs where the ray enters a part, with the entry distance."""
        centre, half, yaw, *_ = self.arrays()
        origin = np.asarray(origin, np.float32)
        dirs = dirs.astype(np.float32)
        n = len(dirs)
        ray, part = self._candidates(origin, dirs, centre, half, yaw)
        c, s = np.cos(yaw[part]), np.sin(yaw[part])
        rel = origin[None] - centre[part]
        d = dirs[ray]
        o = np.stack([rel[:, 0] * c + rel[:, 1] * s, -rel[:, 0] * s + rel[:, 1] * c, rel[:, 2]], -1)
        d = np.stack([d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c, d[:, 2]], -1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t1, t2 = (-half[part] - o) * inv, (half[part] - o) * inv
        near = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf)
        far = np.nan_to_num(np.maximum(t1, t2), nan=np.inf)
        t_in, t_out = near.max(-1), far.min(-1)
        hit = (t_out >= t_in) & (t_in > 0)
        ray, part, t_in, near, d = ray[hit], part[hit], t_in[hit], near[hit], d[hit]
        best_t = np.full(n, np.inf, np.float32)
        np.minimum.at(best_t, ray, t_in)
        first = t_in == best_t[ray]
        best = np.full(n, -2)
        best[ray[first]] = part[first]
        # Normal of the face hit: the axis whose slab was entered last, turned back to LiDAR.
        axis = near[first].argmax(-1)
        rows = np.arange(first.sum())
        local_n = np.zeros((len(rows), 3), np.float32)
        local_n[rows, axis] = -np.sign(d[first][rows, axis])
        cb, sb = np.cos(yaw[part[first]]), np.sin(yaw[part[first]])
        normal = np.zeros((n, 3), np.float32)
        normal[ray[first]] = np.stack([local_n[:, 0] * cb - local_n[:, 1] * sb,
                                       local_n[:, 0] * sb + local_n[:, 1] * cb, local_n[:, 2]], -1)
        with np.errstate(divide="ignore"):
            t_ground = np.where(dirs[:, 2] < 0, (-SENSOR_HEIGHT - origin[2]) / dirs[:, 2], np.inf)
        ground = t_ground < best_t
        t = np.minimum(t_ground, best_t)
        best[ground] = -1
        normal[ground] = (0, 0, 1)
        return t, normal, best, (ray, part, t_in)

    @staticmethod
    def _candidates(origin, dirs, centre, half, yaw):
        """(ray, part) pairs whose direction lies in the part's angular bounding box."""
        if len(centre) == 0:
            return np.zeros(0, int), np.zeros(0, int)
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T     # (8, 3)
        local = signs[None] * half[:, None]
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        corners = np.stack([local[..., 0] * c - local[..., 1] * s, local[..., 0] * s + local[..., 1] * c,
                            local[..., 2]], -1) + centre[:, None] - origin
        mid = np.arctan2(centre[:, 1] - origin[1], centre[:, 0] - origin[0])
        az = np.arctan2(corners[..., 1], corners[..., 0])
        spread = np.abs((az - mid[:, None] + np.pi) % (2 * np.pi) - np.pi).max(1)
        el = np.arctan2(corners[..., 2], np.hypot(corners[..., 0], corners[..., 1]))
        inside = np.linalg.norm(centre - origin, axis=1) < np.linalg.norm(half, axis=1)
        spread = np.where(inside, np.pi, spread)
        ray_az = np.arctan2(dirs[:, 1], dirs[:, 0])
        ray_el = np.arctan2(dirs[:, 2], np.hypot(dirs[:, 0], dirs[:, 1]))
        margin = 1e-3
        close = np.abs((ray_az[:, None] - mid[None] + np.pi) % (2 * np.pi) - np.pi) <= spread + margin
        close &= (ray_el[:, None] >= el.min(1) - margin) & (ray_el[:, None] <= el.max(1) + margin)
        close |= inside[None]
        return np.nonzero(close)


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
        for (x0, x1, y0, y1, z0, z1), material in parts:
            colour = FIXED_COLOURS.get(material, base.get(material))
            local = np.array([(x0 + x1) / 2 - 0.5, (y0 + y1) / 2 - 0.5, (z0 + z1) / 2]) * size
            cy, sy = np.cos(yaw), np.sin(yaw)
            centre = (x + local[0] * cy - local[1] * sy, y + local[0] * sy + local[1] * cy,
                      -SENSOR_HEIGHT + local[2])
            scene.add(centre, [(x1 - x0) * size[0], (y1 - y0) * size[1], abs(z1 - z0) * size[2]], yaw,
                      colour, reflectance, len(objects) - 1)
    return [(name, np.array([x, y, -SENSOR_HEIGHT + size[2] / 2, *size, yaw])) for x, y, _, name, size, yaw in objects]


def sample_clutter(rng, scene, calib):
    """One or two far, unlabelled vehicles: KITTI marks such regions DontCare (2D box only)."""
    labels = []
    for _ in range(rng.integers(1, 3)):
        distance, bearing = rng.uniform(55, 75), rng.uniform(-0.3, 0.3)
        size = np.array([4.0, 1.7, 1.6])
        x, y = distance * np.cos(bearing), distance * np.sin(bearing)
        scene.add((x, y, -SENSOR_HEIGHT + size[2] / 2), size, rng.uniform(-np.pi, np.pi),
                  rng.integers(30, 230, 3), 0.5, -1)
        box = lidar_to_camera_boxes(np.array([[x, y, -SENSOR_HEIGHT + size[2] / 2, *size, 0.0]]), calib)
        x1, y1, x2, y2 = box2d_from_corners(box3d_corners(box), calib, IMAGE_SHAPE)[0]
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
                      (length, depth, height), 0.0, rng.integers(90, 200, 3), rng.uniform(0.05, 0.4), -1)
            x += length + rng.uniform(1, 6)
    for _ in range(rng.integers(3, 8)):
        scene.add((rng.uniform(5, 60), rng.choice([-1, 1]) * rng.uniform(6.5, 8.5), -SENSOR_HEIGHT + 2.5),
                  (0.2, 0.2, 5.0), 0.0, (120, 120, 120), 0.6, -1)


def lidar_scan(rng, scene):
    """HDL-64E-like scan: 64 beams x a full turn, range noise, reflectance by material."""
    elevation = np.radians(BEAMS)[:, None]
    azimuth = np.linspace(-np.pi, np.pi, AZIMUTH_STEPS, endpoint=False)[None] \
        + rng.uniform(0, 2 * np.pi / AZIMUTH_STEPS)
    dirs = np.stack(np.broadcast_arrays(np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                                        np.sin(elevation)), -1).reshape(-1, 3)
    _, _, _, _, reflect, _ = scene.arrays()
    hits = []
    for chunk in np.array_split(dirs, 2):
        t, _, part, _ = scene.cast(np.zeros(3), chunk)
        keep = (part != -2) & (t < MAX_RANGE)
        t = t[keep] + rng.normal(0, 0.02, keep.sum())
        r = np.where(part[keep] >= 0, reflect[np.maximum(part[keep], 0)], 0.25) if len(reflect) \
            else np.full(keep.sum(), 0.25)
        hits.append(np.column_stack([chunk[keep] * t[:, None], np.clip(r + rng.normal(0, 0.03, len(r)), 0, 1)]))
    return np.concatenate(hits).astype(np.float32)


def render(rng, scene, calib, n_objects, scale=2):
    """Camera image (rendered at 1/scale, enlarged) and per object: visible and total pixels."""
    height, width = IMAGE_SHAPE
    v, u = np.mgrid[0:height:scale, 0:width:scale].astype(np.float64) + (scale - 1) / 2
    K, t = calib.P2[:, :3], calib.P2[:, 3]
    centre_rect = -np.linalg.solve(K, t)
    dirs_rect = np.linalg.solve(K, np.stack([u.ravel(), v.ravel(), np.ones(u.size)]))
    origin = calib.rect_to_velo(centre_rect[None])[0]
    rot = calib.rect_to_velo_4x4[:3, :3]
    dirs = (rot @ dirs_rect).T
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    _, _, _, colour, _, owner = scene.arrays()
    pixels, visible, total = [], np.zeros(n_objects), np.zeros(n_objects)
    for chunk in np.array_split(dirs, 2):
        dist, normal, part, (ray, hit_part, _) = scene.cast(origin, chunk)
        shade = 0.35 + 0.65 * np.clip(normal @ LIGHT, 0, 1)[:, None]
        col = np.where((part >= 0)[:, None], colour[np.maximum(part, 0)] if len(colour) else 0, GROUND_COLOUR)
        ground_tex = 1 + 0.08 * np.sin(np.where(np.isfinite(dist), dist, 0) * 3.0)[:, None]
        col = np.where((part == -1)[:, None], col * ground_tex, col * shade)
        sky = SKY_COLOUR * (0.8 + 0.2 * (1 - np.clip(chunk[:, 2:3] * 4, 0, 1)))
        pixels.append(np.where((part == -2)[:, None], sky, col))
        first = np.where(part >= 0, owner[np.maximum(part, 0)] if len(owner) else -1, -1)
        visible += np.bincount(first[first >= 0], minlength=n_objects)[:n_objects]
        hit_owner = owner[hit_part]
        pairs = np.unique(np.stack([ray[hit_owner >= 0], hit_owner[hit_owner >= 0]]), axis=1)
        total += np.bincount(pairs[1], minlength=n_objects)[:n_objects]
    image = np.concatenate(pixels).reshape(u.shape + (3,))
    image = np.repeat(np.repeat(image, scale, 0), scale, 1)[:height, :width]
    image = image + rng.normal(0, 6, image.shape)
    return np.clip(image, 0, 255).astype(np.uint8), visible, total


def occlusion_level(visible_fraction):
    """KITTI's 0 (fully visible), 1 (partly), 2 (largely occluded), 3 (unknown / hidden)."""
    return int(np.searchsorted([0.2, 0.5, 0.8], visible_fraction, side="right").__rsub__(3))


def make_frame(seed):
    """One synthetic frame: (points (N, 4), RGB image, list[Object3D])."""
    rng = np.random.default_rng(seed)
    calib = calibration()
    scene = Scene()
    objects = sample_objects(rng, scene, int(rng.integers(1, 6)))
    dont_care = sample_clutter(rng, scene, calib)
    sample_background(rng, scene)
    points = lidar_scan(rng, scene)
    image, visible, total = render(rng, scene, calib, len(objects))
    labels = []
    for k, (name, lidar_box) in enumerate(objects):
        box = lidar_to_camera_boxes(lidar_box[None], calib)
        corners = box3d_corners(box)
        clipped = box2d_from_corners(corners, calib, IMAGE_SHAPE)[0]
        uv = calib.rect_to_image(corners[0])
        full = np.array([*uv.min(0), *uv.max(0)])
        if np.any(np.isnan(clipped)) or clipped[2] - clipped[0] < 2 or clipped[3] - clipped[1] < 2:
            continue
        area = lambda b: max(b[2] - b[0], 0) * max(b[3] - b[1], 0)
        truncation = float(np.clip(1 - area(clipped) / max(area(full), 1e-6), 0, 1))
        fraction = visible[k] / total[k] if total[k] else 0.0
        x, y, z, h, w, l, ry = box[0]
        labels.append(Object3D(name, round(truncation, 2), occlusion_level(fraction),
                               float(observation_angle(box)[0]), tuple(clipped), h, w, l, x, y, z, ry))
    return points, image, labels + dont_care


def write_split_files(out, ids, seed, test_frames=0):
    """train and val: the first len(ids) - test_frames frames shuffled by `seed` and halved; test:
    the last `test_frames` frames, made after and apart from both (so a set written with a test
    split has the train and val of the same set written without one)."""
    pool = len(ids) - test_frames
    order = np.random.default_rng(seed).permutation(pool)
    n_train = max(1, pool // 2)
    splits = {"train": sorted(order[:n_train]), "val": sorted(order[n_train:])}
    if test_frames:
        splits["test"] = range(pool, len(ids))
    for name, chosen in splits.items():
        write_text_atomic(out / "ImageSets" / f"{name}.txt", "".join(f"{ids[i]}\n" for i in chosen))
    write_text_atomic(out / "ImageSets" / "all.txt", "".join(f"{i}\n" for i in ids))


def write_frame(training, frame_id, seed):
    """One frame's four files; every frame has its own seed, so the bytes do not depend on who writes it."""
    points, image, labels = make_frame(seed * 1_000_003 + int(frame_id))
    write_bytes_atomic(training / "velodyne" / f"{frame_id}.bin", points.astype("<f4").tobytes())
    write_png_atomic(training / "image_2" / f"{frame_id}.png", image)
    write_text_atomic(training / "calib" / f"{frame_id}.txt", CALIB_TEXT)
    write_labels(training / "label_2" / f"{frame_id}.txt", labels)
    return frame_id


def generate(out, frames, seed=0, progress=False, workers=None, test_frames=0):
    """Write `frames` frames and the split files (`write_split_files`); over `workers` processes (default: one per
    core this process may use), started fresh (spawn: the caller may hold TensorFlow's or
    OpenCV's threads)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from functools import partial
    out = Path(out)
    training = out / "training"
    for sub in ("velodyne", "image_2", "calib", "label_2"):
        (training / sub).mkdir(parents=True, exist_ok=True)
    ids = [f"{i:06d}" for i in range(frames)]
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    workers = min(workers or cores, frames)
    write = partial(write_frame, training, seed=seed)

    def wait_for(written):
        if progress:
            from tqdm import tqdm
            written = tqdm(written, total=frames, desc="synthetic KITTI", unit="frame")
        for _ in written:
            pass

    if workers == 1:
        wait_for(map(write, ids))
    else:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            wait_for(pool.map(write, ids, chunksize=4))
    write_split_files(out, ids, seed, test_frames)
    return ids


def main(argv=None):
    from .cli import command_parser, count, out_folder, positive_int
    parser = command_parser("python -m kitti.synth",
                            "Write synthetic KITTI: ray-cast LiDAR and rendered camera images of simple street "
                            "scenes, with labels, calibration and split files: the last --test-frames frames are "
                            "the test split, the others are shuffled and halved into train and val.",
                            "python -m kitti.synth --out data/synth --frames 450")
    parser.add_argument("--out", type=out_folder, required=True, help="data root to write (KITTI layout)")
    parser.add_argument("--frames", type=positive_int, default=20, help="number of frames")
    parser.add_argument("--test-frames", type=count, help="frames of the test split (default: a third of --frames)")
    parser.add_argument("--seed", type=int, default=0, help="seed: the same seed writes the same bytes")
    args = parser.parse_args(argv)
    test_frames = args.frames // 3 if args.test_frames is None else args.test_frames
    if test_frames >= args.frames:
        parser.error(f"--test-frames {test_frames}: must be under --frames {args.frames} (train needs a frame)")
    generate(args.out, args.frames, args.seed, progress=True, test_frames=test_frames)
    print(f"wrote {args.frames} synthetic frames to {args.out} ({test_frames} of them the test split)")


if __name__ == "__main__":
    main()
