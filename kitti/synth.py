"""Synthetic KITTI: ray-cast LiDAR and rendered camera images of street scenes.

`python -m kitti.synth --out DIR --frames N --seed S` writes a complete KITTI layout
(training/{velodyne,image_2,calib,label_2}, ImageSets/{train,val,test}.txt), so the detector,
the classifier and the fusion can be trained and shown without the real dataset.

One scene feeds both sensors: every object is a few oriented boxes ("parts") in the LiDAR frame
over a ground plane; a spinning 64-beam LiDAR and the image_2 camera of a real KITTI calibration
cast rays into the same parts. Labels come from the scene: the 2D box is the projected 3D box
clipped to the image (as KITTI's are), truncation from that clipping, occlusion from the render's
depth buffer. Two kinds of scene (`--scenes`): `kitti` (the default, `kitti.streets`: KITTI's class
mix and sizes, several body shapes a class with the test split's held out, parked rows, clutter,
sloped ground and kerbs, an HDL-64E whose rays can return nothing) and `simple` (`kitti.simple_scenes`:
one template a class, evenly spaced beams that always return; the fusion demo's frames).
"""
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import simple_scenes, streets
from .calib import Calibration
from .geometry import box2d_from_corners, box3d_corners, lidar_to_camera_boxes, observation_angle
from .io import Object3D, write_bytes_atomic, write_labels, write_png_atomic, write_text_atomic
from .simple_scenes import SENSOR_HEIGHT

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
MAX_RANGE = 120.0
AZIMUTH_STEPS = 1800           # 0.2 degree steps, a full turn


@dataclass(frozen=True)
class Sensor:
    """A spinning 64-beam LiDAR: beam elevations (degrees) and whether rays can return nothing."""
    beams: tuple
    dropouts: bool


# Evenly spaced beams, every ray returning: the simple scenes' sensor.
EVEN_64 = Sensor(tuple(np.linspace(2.0, -24.8, 64)), dropouts=False)
# The Velodyne HDL-64E S2: an upper block of 32 lasers from +2.0 to -8.33 degrees (about 1/3 degree
# apart) and a lower block of 32 from -8.83 to -24.33 (about 1/2 degree apart), as its manual gives.
HDL64E = Sensor(tuple(np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.33, 32)])), dropouts=True)
# Material -> (probability of a return at normal incidence and short range, range noise sd in metres).
RETURNS = {"glass": (0.3, 0.02), "vegetation": (0.85, 0.08)}
DEFAULT_RETURN = (1.0, 0.02)
SIGNAL_RANGE = 30.0            # metres: the return's strength falls as (SIGNAL_RANGE / r)^2 ...
SIGNAL_SCALE = 0.005           # ... times reflectance times cos(incidence); P(return) = 1 - exp(-strength / this)
GROUND_COLOUR = np.array([95, 95, 100], dtype=np.float32)
SKY_COLOUR = np.array([170, 200, 235], dtype=np.float32)
LIGHT = np.array([0.4, 0.3, 0.87]) / np.linalg.norm([0.4, 0.3, 0.87])


def calibration():
    values = {k.strip(): np.array(v.split(), float) for k, v in
              (line.split(":", 1) for line in CALIB_TEXT.splitlines())}
    return Calibration(values["P2"], values["R0_rect"], values["Tr_velo_to_cam"])


class Scene:
    """Oriented boxes in the LiDAR frame (centre, half size, yaw, colour, reflectance, owner, material)
    over a ground plane z = ground[0] + ground[1] x + ground[2] y of reflectance `ground_reflectance`."""

    def __init__(self, ground=(-SENSOR_HEIGHT, 0.0, 0.0), ground_reflectance=0.25):
        self.centre, self.half, self.yaw, self.colour, self.reflect, self.owner, self.material = \
            [], [], [], [], [], [], []
        self.ground, self.ground_reflectance = tuple(ground), ground_reflectance

    def add(self, centre, size, yaw, colour, reflectance, owner, material):
        self.centre.append(centre)
        self.half.append(np.asarray(size) / 2)
        self.yaw.append(yaw)
        self.colour.append(colour)
        self.reflect.append(reflectance)
        self.owner.append(owner)
        self.material.append(material)

    def ground_z(self, x, y):
        z0, gx, gy = self.ground
        return z0 + gx * np.asarray(x) + gy * np.asarray(y)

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
        # The ground plane z = z0 + gx x + gy y: o_z + t d_z = z0 + gx (o_x + t d_x) + gy (o_y + t d_y).
        z0, gx, gy = self.ground
        rise = z0 + gx * origin[0] + gy * origin[1] - origin[2]
        fall = dirs[:, 2] - gx * dirs[:, 0] - gy * dirs[:, 1]
        with np.errstate(divide="ignore"):
            t_ground = np.where(fall < 0, rise / fall, np.inf)
        ground = t_ground < best_t
        t = np.minimum(t_ground, best_t)
        best[ground] = -1
        normal[ground] = np.array([-gx, -gy, 1]) / np.sqrt(1 + gx * gx + gy * gy)
        return t, normal, best, (ray, part, t_in)

    @staticmethod
    def _candidates(origin, dirs, centre, half, yaw):
        """(ray, part) pairs, ray-major, whose direction lies in the part's angular bounding box: the rays
        sorted by azimuth once, each part's azimuth interval looked up in them, then its elevations."""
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
        margin = 1e-3
        spread = np.where(inside, np.pi, spread) + margin
        ray_az = np.arctan2(dirs[:, 1], dirs[:, 0])
        ray_el = np.arctan2(dirs[:, 2], np.hypot(dirs[:, 0], dirs[:, 1]))
        order = np.argsort(ray_az, kind="stable")
        sorted_az = ray_az[order]
        # Each part's interval [mid - spread, mid + spread], wrapped into [-pi, pi) as up to two pieces.
        lo, hi = mid - spread, mid + spread
        pieces = [(np.maximum(lo, -np.pi), np.minimum(hi, np.pi)), (lo + 2 * np.pi, np.full_like(lo, np.pi)),
                  (np.full_like(hi, -np.pi), hi - 2 * np.pi)]
        rays, parts = [], []
        for a, b in pieces:
            start, stop = np.searchsorted(sorted_az, a, "left"), np.searchsorted(sorted_az, b, "right")
            count = np.maximum(stop - start, 0)
            part = np.repeat(np.arange(len(centre)), count)
            within = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
            rays.append(order[np.repeat(start, count) + within])
            parts.append(part)
        ray, part = np.concatenate(rays), np.concatenate(parts)
        keep = (ray_el[ray] >= el.min(1)[part] - margin) & (ray_el[ray] <= el.max(1)[part] + margin) | inside[part]
        ray, part = ray[keep], part[keep]
        pair = np.unique(ray.astype(np.int64) * len(centre) + part)
        return pair // len(centre), pair % len(centre)


def beam_directions(rng, sensor):
    """Unit directions of one turn: every beam at AZIMUTH_STEPS azimuths, the turn's start random."""
    elevation = np.radians(np.array(sensor.beams))[:, None]
    azimuth = np.linspace(-np.pi, np.pi, AZIMUTH_STEPS, endpoint=False)[None] \
        + rng.uniform(0, 2 * np.pi / AZIMUTH_STEPS)
    return np.stack(np.broadcast_arrays(np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                                        np.sin(elevation)), -1).reshape(-1, 3)


def return_probability(reflectance, cos_incidence, distance, base):
    """P(a ray comes back): base (by material) x (1 - exp(-r cos(theta) (R0 / d)^2 / s))."""
    strength = reflectance * np.abs(cos_incidence) * (SIGNAL_RANGE / np.maximum(distance, 1.0)) ** 2
    return base * (1 - np.exp(-strength / SIGNAL_SCALE))


def lidar_scan(rng, scene, sensor):
    """One turn of `sensor`: the points (x, y, z, reflectance) of the rays that return, with range
    noise; with `sensor.dropouts` a ray returns with `return_probability`, intensity falls with the
    angle of incidence and range noise is the material's."""
    dirs = beam_directions(rng, sensor)
    _, _, _, _, reflect, _ = scene.arrays()
    # Per part, and last for the ground (index -1): P(return) at normal incidence and range noise.
    base = np.array([RETURNS.get(m, DEFAULT_RETURN)[0] for m in scene.material] + [DEFAULT_RETURN[0]])
    noise = np.array([RETURNS.get(m, DEFAULT_RETURN)[1] for m in scene.material] + [DEFAULT_RETURN[1]])
    hits = []
    for chunk in np.array_split(dirs, 2):
        t, normal, part, _ = scene.cast(np.zeros(3), chunk)
        keep = (part != -2) & (t < MAX_RANGE)
        r = np.where(part >= 0, reflect[np.maximum(part, 0)], scene.ground_reflectance) if len(reflect) \
            else np.full(len(t), scene.ground_reflectance)
        cos_incidence = np.einsum("ij,ij->i", normal, chunk)
        if sensor.dropouts:
            keep &= rng.uniform(size=len(t)) < return_probability(r, cos_incidence, t, base[part])
            sigma = noise[part[keep]]
            r = r * (0.4 + 0.6 * np.abs(cos_incidence))
        else:
            sigma = DEFAULT_RETURN[1]
        t, r = t[keep] + rng.normal(0, sigma, keep.sum()), r[keep]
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


def camera_label(lidar_box, calib):
    """(camera box (7,), its 2D box clipped to the image, truncation) of a LiDAR box, or None where
    less than 2 x 2 pixels of it are in the image: the objects KITTI labels."""
    box = lidar_to_camera_boxes(lidar_box[None], calib)
    corners = box3d_corners(box)
    clipped = box2d_from_corners(corners, calib, IMAGE_SHAPE)[0]
    if np.any(np.isnan(clipped)) or clipped[2] - clipped[0] < 2 or clipped[3] - clipped[1] < 2:
        return None
    uv = calib.rect_to_image(corners[0])
    full = np.array([*uv.min(0), *uv.max(0)])
    area = lambda b: max(b[2] - b[0], 0) * max(b[3] - b[1], 0)
    return box[0], clipped, float(np.clip(1 - area(clipped) / max(area(full), 1e-6), 0, 1))


# The scenes `make_frame` can write: each a layout (kitti.streets or kitti.simple_scenes) and its sensor.
SCENES = {"kitti": (streets.layout, HDL64E), "simple": (simple_scenes.layout, EVEN_64)}


def make_frame(seed, scenes="kitti", held_out=False):
    """One synthetic frame: (points (N, 4), RGB image, list[Object3D], the body shape of each label
    (None for DontCare)). `held_out`: the test split's frame, built of the held-out body shapes."""
    layout, sensor = SCENES[scenes]
    rng = np.random.default_rng(seed)
    calib = calibration()
    scene = Scene()
    objects, dont_care = layout(rng, scene, calib, IMAGE_SHAPE, held_out)
    points = lidar_scan(rng, scene, sensor)
    image, visible, total = render(rng, scene, calib, len(objects))
    labels, bodies = [], []
    for k, (name, lidar_box, body) in enumerate(objects):
        seen = camera_label(lidar_box, calib)
        if seen is None:
            continue
        box, clipped, truncation = seen
        fraction = visible[k] / total[k] if total[k] else 0.0
        x, y, z, h, w, l, ry = box
        labels.append(Object3D(name, round(truncation, 2), occlusion_level(fraction),
                               float(observation_angle(box[None])[0]), tuple(clipped), h, w, l, x, y, z, ry))
        bodies.append(body)
    return points, image, labels + dont_care, bodies + [None] * len(dont_care)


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


def frame_seed(seed, frame_id):
    """Every frame has its own seed, so its bytes do not depend on who writes it."""
    return seed * 1_000_003 + int(frame_id)


def write_frame(training, frame_id, held_out=False, seed=0, scenes="kitti"):
    """One frame's four files (`held_out`: a test frame, of the held-out body shapes)."""
    points, image, labels, _ = make_frame(frame_seed(seed, frame_id), scenes, held_out)
    write_bytes_atomic(training / "velodyne" / f"{frame_id}.bin", points.astype("<f4").tobytes())
    write_png_atomic(training / "image_2" / f"{frame_id}.png", image)
    write_text_atomic(training / "calib" / f"{frame_id}.txt", CALIB_TEXT)
    write_labels(training / "label_2" / f"{frame_id}.txt", labels)
    return frame_id


def generate(out, frames, seed=0, progress=False, workers=None, test_frames=0, scenes="kitti"):
    """Write `frames` frames of `scenes` and the split files (`write_split_files`; the last `test_frames`
    frames, the test split, built of the held-out body shapes); over `workers` processes (default: one per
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
    write = partial(write_frame, training, seed=seed, scenes=scenes)
    held_out = [k >= frames - test_frames for k in range(frames)]

    def wait_for(written):
        if progress:
            from tqdm import tqdm
            written = tqdm(written, total=frames, desc="synthetic KITTI", unit="frame")
        for _ in written:
            pass

    if workers == 1:
        wait_for(map(write, ids, held_out))
    else:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            wait_for(pool.map(write, ids, held_out, chunksize=4))
    write_split_files(out, ids, seed, test_frames)
    return ids


def main(argv=None):
    from .cli import command_parser, count, out_folder, positive_int, random_seed
    parser = command_parser("python -m kitti.synth",
                            "Write synthetic KITTI: ray-cast LiDAR and rendered camera images of street scenes, "
                            "with labels, calibration and split files: the last --test-frames frames are the test "
                            "split (built of body shapes train and val never contain), the others are shuffled "
                            "and halved into train and val.",
                            "python -m kitti.synth --out data/synth --frames 450")
    parser.add_argument("--out", type=out_folder, required=True, help="data root to write (KITTI layout)")
    parser.add_argument("--frames", type=positive_int, default=20, help="number of frames")
    parser.add_argument("--test-frames", type=count, help="frames of the test split (default: a third of --frames)")
    parser.add_argument("--seed", type=random_seed, default=0, help="seed: the same seed writes the same bytes")
    parser.add_argument("--scenes", choices=sorted(SCENES), default="kitti",
                        help="kitti: KITTI's variety, test's body shapes held out (default); simple: one template "
                             "a class (the fusion demo's frames)")
    args = parser.parse_args(argv)
    test_frames = args.frames // 3 if args.test_frames is None else args.test_frames
    if test_frames >= args.frames:
        parser.error(f"--test-frames {test_frames}: must be under --frames {args.frames} (train needs a frame)")
    generate(args.out, args.frames, args.seed, progress=True, test_frames=test_frames, scenes=args.scenes)
    print(f"wrote {args.frames} synthetic frames to {args.out} ({test_frames} of them the test split)")


if __name__ == "__main__":
    main()
