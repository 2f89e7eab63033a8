"""Street scenes with KITTI's variety (`kitti.synth`'s default scenes).

A straight road at a small heading, kerbs with raised sidewalks, ground with a slope; along both
sides buildings, walls with gaps, fences, hedges, trees, lamp posts and signs (clutter that is not
an object); sometimes a cross street. The labelled objects (`kitti.bodies`' shapes, KITTI's sizes):
rows of cars parked along the kerb, traffic in the lanes and crossing, pedestrians and cyclists on
the sidewalks and the road, out to 70 m. Nothing labelled overlaps anything else (checked as each
is placed, in the bird's-eye view); far vehicles are DontCare regions, as KITTI marks them.

Class mix: KITTI's training labels hold 28,742 cars, 2,914 vans, 1,094 trucks, 4,487 pedestrians
and 1,627 cyclists (74 / 7.5 / 2.8 / 11.5 / 4.2 %); each context below draws its classes so that
the labelled mix comes near it (cars the large majority: measured in tests/test_synth.py).
"""
import numpy as np

from .bodies import add_parts, sample_body
from .geometry import box2d_from_corners, box3d_corners, lidar_to_camera_boxes
from .io import Object3D
from .iou import bev_intersection_pairs
from .simple_scenes import SENSOR_HEIGHT

PARKED_MIX = {"Car": 0.90, "Van": 0.08, "Truck": 0.02}
TRAFFIC_MIX = {"Car": 0.74, "Van": 0.10, "Truck": 0.10, "Cyclist": 0.06}
WALKER_MIX = {"Pedestrian": 0.85, "Cyclist": 0.15}
PARKED_GAP = (0.4, 1.6)        # metres between a parked car's bumper and the next one's
MAX_DISTANCE = 70.0            # metres ahead: the farthest labelled object
GAP = 0.15                     # metres kept free around every labelled object's footprint
SEGMENT = 10.0                 # metres: the length of a sidewalk slab (each at its own ground height)
GROUND_REFLECTANCE = 0.18      # asphalt
FIXED_COLOURS = {"glass": (40, 50, 60), "tyre": (20, 20, 20), "frame": (60, 60, 70)}
FIXED_REFLECTANCES = {"glass": 0.05, "tyre": 0.08, "frame": 0.4, "skin": 0.35}


class Street:
    """The road's frame: u along the road, v across it (left positive), ego at u = v = 0."""

    def __init__(self, rng):
        self.heading = rng.uniform(-0.12, 0.12)
        self.kerb = {-1: rng.uniform(2.5, 7.0), 1: rng.uniform(3.0, 10.0)}        # |v| of the right, left kerb
        self.sidewalk = {side: rng.uniform(2.0, 4.5) for side in (-1, 1)}
        self.kerb_height = {side: rng.uniform(0.10, 0.18) if rng.uniform() < 0.8 else 0.0 for side in (-1, 1)}
        self.ground = (-SENSOR_HEIGHT, rng.uniform(-0.012, 0.012), rng.uniform(-0.01, 0.01))
        self.cross = (rng.uniform(15, 45), rng.uniform(8, 14)) if rng.uniform() < 0.3 else None

    def to_lidar(self, u, v):
        c, s = np.cos(self.heading), np.sin(self.heading)
        return u * c - v * s, u * s + v * c

    def ground_z(self, u, v, on_sidewalk=False):
        x, y = self.to_lidar(u, v)
        z0, gx, gy = self.ground
        return z0 + gx * x + gy * y + (self.kerb_height[int(np.sign(v))] if on_sidewalk else 0.0)

    def in_cross_street(self, u, half_length=0.0):
        return self.cross is not None and abs(u - self.cross[0]) < self.cross[1] / 2 + half_length

    def sidewalk_band(self, side):
        """(inner, outer) |v| of the sidewalk on `side`."""
        return self.kerb[side], self.kerb[side] + self.sidewalk[side]


class Footprints:
    """BEV rectangles [x, y, l, w, yaw] of everything placed; a new one must overlap none."""

    def __init__(self):
        self.rects = np.zeros((0, 5))

    def free(self, rect, gap=GAP):
        if not len(self.rects):
            return True
        grown = np.asarray(rect, float) + [0, 0, 2 * gap, 2 * gap, 0]
        return not np.any(bev_intersection_pairs(np.repeat(grown[None], len(self.rects), 0), self.rects) > 0)

    def add(self, rect):
        self.rects = np.vstack([self.rects, rect])


def _static(scene, street, footprints, u, v, size, yaw_offset, colour, reflectance, material, bottom=None,
            blocks=True):
    """One unlabelled box (l along the road, w across, h) standing at (u, v)."""
    x, y = street.to_lidar(u, v)
    z = street.ground_z(u, v) if bottom is None else bottom
    yaw = street.heading + yaw_offset
    scene.add((x, y, z + size[2] / 2), size, yaw, colour, reflectance, -1, material)
    if blocks:
        footprints.add([x, y, size[0], size[1], yaw])


def sidewalks(rng, scene, street):
    """Raised slabs from each kerb outward (none across a cross street), SEGMENT m at a time."""
    for side in (-1, 1):
        height = street.kerb_height[side]
        if not height:
            continue
        inner, outer = street.sidewalk_band(side)
        for u in np.arange(-20.0, 90.0, SEGMENT):
            if street.in_cross_street(u + SEGMENT / 2, SEGMENT / 2):
                continue
            v = side * (inner + outer) / 2
            _static(scene, street, None, u + SEGMENT / 2, v, (SEGMENT, outer - inner, height), 0.0,
                    (150, 150, 145), 0.3, "concrete", blocks=False)


def frontage(rng, scene, street, footprints):
    """Behind each sidewalk: buildings, walls with gaps, fences, hedges and open lots, piece by piece."""
    for side in (-1, 1):
        u = rng.uniform(-25, -5)
        base = street.sidewalk_band(side)[1]
        while u < 95:
            kind = rng.choice(["building", "wall", "fence", "hedge", "open"], p=[0.4, 0.15, 0.15, 0.15, 0.15])
            length = rng.uniform(8, 28) if kind == "building" else rng.uniform(4, 16)
            if street.in_cross_street(u + length / 2, length / 2):
                u += length
                continue
            setback = rng.uniform(0, 6) if kind == "building" else rng.uniform(0, 1.5)
            if kind == "building":
                depth, height = rng.uniform(6, 12), rng.uniform(4, 15)
                _static(scene, street, footprints, u + length / 2, side * (base + setback + depth / 2),
                        (length, depth, height), 0.0, rng.integers(90, 200, 3), rng.uniform(0.1, 0.4), "wall")
            elif kind == "wall":
                height, at = rng.uniform(0.8, 2.2), u
                while at < u + length:                       # pieces of 2-6 m with 1-3 m gaps
                    piece = min(rng.uniform(2, 6), u + length - at)
                    _static(scene, street, footprints, at + piece / 2, side * (base + setback + 0.15),
                            (piece, 0.3, height), 0.0, rng.integers(110, 190, 3), rng.uniform(0.15, 0.4), "wall")
                    at += piece + rng.uniform(1, 3)
            elif kind == "fence":
                height, v = rng.uniform(1.0, 1.8), side * (base + setback + 0.05)
                colour, spacing = rng.integers(70, 160, 3), rng.uniform(2, 3)
                for at in np.arange(u, u + length, spacing):
                    _static(scene, street, footprints, at, v, (0.08, 0.08, height), 0.0, colour, 0.3, "metal")
                for rail in (0.35, 0.9):
                    _static(scene, street, footprints, u + length / 2, v, (length, 0.04, 0.06), 0.0, colour, 0.3,
                            "metal", bottom=street.ground_z(u + length / 2, v) + rail * height)
            elif kind == "hedge":
                depth, height = rng.uniform(0.6, 1.4), rng.uniform(0.8, 2.2)
                _static(scene, street, footprints, u + length / 2, side * (base + setback + depth / 2),
                        (length, depth, height), 0.0, (rng.integers(40, 90), rng.integers(80, 140), rng.integers(30, 70)),
                        rng.uniform(0.3, 0.6), "vegetation")
            u += length + (rng.uniform(0.5, 5) if kind == "building" else 0)


def street_furniture(rng, scene, street, footprints):
    """On the sidewalks: rows of trees (a trunk and a crown of a few boxes), lamp posts, signs."""
    for side in (-1, 1):
        inner, outer = street.sidewalk_band(side)
        if rng.uniform() < 0.5:
            u = rng.uniform(-10, 5)
            while u < 85:
                v = side * (inner + rng.uniform(1.0, 1.5))
                if not street.in_cross_street(u, 3):
                    trunk = rng.uniform(2.0, 3.5)
                    _static(scene, street, footprints, u, v, (0.3, 0.3, trunk), 0.0, (90, 70, 50), 0.3, "vegetation")
                    green = (rng.integers(30, 80), rng.integers(70, 130), rng.integers(20, 60))
                    for _ in range(rng.integers(2, 4)):        # the crown: a few boxes, over the sidewalk's side
                        size = rng.uniform(1.5, 3.0, 3)
                        _static(scene, street, footprints, u + rng.uniform(-0.6, 0.6), v + side * rng.uniform(0, 0.6),
                                size, rng.uniform(-0.5, 0.5), green, rng.uniform(0.3, 0.6), "vegetation",
                                bottom=street.ground_z(u, v) + trunk - 0.3 + rng.uniform(0, 1.0))
                u += rng.uniform(6, 12)
        for u in np.arange(rng.uniform(-5, 10), 90, rng.uniform(20, 35)):
            if not street.in_cross_street(u, 1):
                _static(scene, street, footprints, u, side * (inner + 0.3), (0.2, 0.2, rng.uniform(6, 8)), 0.0,
                        (120, 120, 125), 0.5, "metal")
    for _ in range(rng.integers(1, 4)):
        side, u = rng.choice([-1, 1]), rng.uniform(3, 60)
        v = side * (street.kerb[side] + 0.4)
        if street.in_cross_street(u, 1) or not footprints.free(np.r_[street.to_lidar(u, v), 0.7, 0.3, street.heading]):
            continue
        pole = rng.uniform(2.0, 3.0)
        _static(scene, street, footprints, u, v, (0.08, 0.08, pole), 0.0, (130, 130, 130), 0.5, "metal")
        colour = [(230, 230, 230), (30, 70, 170), (200, 30, 30)][rng.integers(3)]
        _static(scene, street, None, u, v, (0.05, 0.7, 0.6), np.pi / 2 * rng.integers(2), colour, 0.95, "sign",
                bottom=street.ground_z(u, v) + pole, blocks=False)


def colours_of(rng):
    """Each material's colour and reflectance for one object: dark paint reflects little."""
    paint = rng.integers(20, 235, 3)
    colours = {**FIXED_COLOURS, "paint": paint, "cargo": rng.integers(120, 250, 3),
               "shirt": rng.integers(20, 250, 3), "trousers": rng.integers(10, 120, 3), "coat": rng.integers(20, 160, 3),
               "bag": rng.integers(20, 200, 3), "skin": rng.integers(90, 225) * np.array([1.0, 0.78, 0.62])}
    reflectances = {**FIXED_REFLECTANCES, "paint": float(np.clip(0.03 + 0.6 * paint.mean() / 255 + rng.normal(0, 0.05),
                                                                0.02, 0.8)),
                    "cargo": rng.uniform(0.3, 0.8), "shirt": rng.uniform(0.1, 0.6), "trousers": rng.uniform(0.1, 0.5),
                    "coat": rng.uniform(0.1, 0.5), "bag": rng.uniform(0.1, 0.5)}
    return colours, reflectances


class Objects:
    """The labelled objects placed so far: (class, LiDAR box, archetype name)."""

    def __init__(self, rng, scene, street, footprints, held_out):
        self.rng, self.scene, self.street, self.footprints, self.held_out = rng, scene, street, footprints, held_out
        self.placed = []

    def body(self, name):
        return sample_body(self.rng, name, self.held_out)

    def place(self, name, body, u, v, yaw_offset, on_sidewalk=False):
        """Put the object at (u, v) if its footprint is free and it is within MAX_DISTANCE; True if placed."""
        arche, size, parts = body
        x, y = self.street.to_lidar(u, v)
        yaw = self.street.heading + yaw_offset
        rect = [x, y, size[0], size[1], yaw]
        if x > MAX_DISTANCE or not self.footprints.free(rect):
            return False
        bottom = self.street.ground_z(u, v, on_sidewalk)
        colours, reflectances = colours_of(self.rng)
        add_parts(self.scene, x, y, bottom, size, yaw, parts, colours, reflectances, len(self.placed))
        self.footprints.add(rect)
        self.placed.append((name, np.array([x, y, bottom + size[2] / 2, *size, yaw]), arche.name))
        return True

    def draw(self, mix):
        return str(self.rng.choice(list(mix), p=list(mix.values())))


def parked_rows(objects, street):
    """Rows of parked vehicles along each kerb, bumper to bumper PARKED_GAP apart, facing the traffic."""
    rng = objects.rng
    for side in (-1, 1):
        if rng.uniform() > 0.6:
            continue
        u = rng.uniform(-8, 35)
        facing = 0.0 if side == -1 or rng.uniform() < 0.5 else np.pi
        for _ in range(rng.integers(2, 9)):
            name = objects.draw(PARKED_MIX)
            body = objects.body(name)
            length, width = body[1][0], body[1][1]
            if rng.uniform() < 0.1:                                  # an empty slot
                u += 5.5
            if street.in_cross_street(u + length / 2, length / 2):
                u = street.cross[0] + street.cross[1] / 2 + 1
            v = side * (street.kerb[side] - width / 2 - rng.uniform(0.15, 0.5))
            objects.place(name, body, u + length / 2, v, facing + rng.normal(0, 0.03))
            u += length + rng.uniform(*PARKED_GAP)


def traffic(objects, street):
    """Vehicles (and cyclists) in the lanes, each way; sometimes a few crossing at the cross street."""
    rng = objects.rng
    for _ in range(rng.poisson(2.0)):
        name = objects.draw(TRAFFIC_MIX)
        body = objects.body(name)
        width = body[1][1]
        right, left = -street.kerb[-1] + width / 2 + 0.3, street.kerb[1] - width / 2 - 0.3
        if right >= left:
            continue
        v = rng.uniform(right, left) if name != "Cyclist" else rng.choice([right, left])
        oncoming = v > (left + right) / 2 + 1.0 and rng.uniform() < 0.7
        for _ in range(10):
            if objects.place(name, body, rng.uniform(3, MAX_DISTANCE), v, np.pi * oncoming + rng.normal(0, 0.04)):
                break
    if street.cross is not None:
        centre, width = street.cross
        for _ in range(rng.integers(0, 3)):
            name = objects.draw(TRAFFIC_MIX)
            body = objects.body(name)
            side = rng.choice([-1, 1])
            v = side * rng.uniform(street.kerb[side] + 1, street.kerb[side] + 25)
            u = centre + rng.uniform(-width / 2 + body[1][1], width / 2 - body[1][1])
            objects.place(name, body, u, v, side * np.pi / 2 * rng.choice([-1, 1]) + rng.normal(0, 0.05))


def walkers(objects, street):
    """Pedestrians (alone or in groups of two or three) and cyclists on the sidewalks, some crossing."""
    rng = objects.rng
    for _ in range(rng.poisson(1.3)):
        side, u0 = rng.choice([-1, 1]), rng.uniform(2, 60)
        along = rng.choice([0, np.pi])
        crossing = rng.uniform() < 0.15
        for k in range(rng.choice([1, 2, 3], p=[0.6, 0.3, 0.1])):
            name = objects.draw(WALKER_MIX)
            body = objects.body(name)
            reach = np.hypot(body[1][0], body[1][1]) / 2
            if crossing:
                v, yaw, on_sidewalk = rng.uniform(-street.kerb[-1] + reach, street.kerb[1] - reach), \
                    side * np.pi / 2 + rng.normal(0, 0.2), False
            else:
                inner, outer = street.sidewalk_band(side)
                if outer - inner < 2 * reach + 0.2:
                    continue
                v = side * rng.uniform(inner + reach + 0.1, outer - reach - 0.1)
                yaw = along + rng.normal(0, 0.3) if rng.uniform() < 0.7 else rng.uniform(-np.pi, np.pi)
                on_sidewalk = street.kerb_height[side] > 0
            objects.place(name, body, u0 + 1.2 * k, v, yaw, on_sidewalk)


def far_vehicles(rng, scene, street, calib, image_shape):
    """One or two vehicles beyond MAX_DISTANCE in the road: KITTI marks such regions DontCare (2D box only)."""
    labels = []
    for _ in range(rng.integers(1, 3)):
        u, v = rng.uniform(MAX_DISTANCE + 3, 90), rng.uniform(-street.kerb[-1] + 1, street.kerb[1] - 1)
        x, y = street.to_lidar(u, v)
        size = np.array([rng.uniform(3.5, 5), rng.uniform(1.6, 1.9), rng.uniform(1.4, 1.8)])
        bottom = street.ground_z(u, v)
        scene.add((x, y, bottom + size[2] / 2), size, street.heading + rng.normal(0, 0.05),
                  rng.integers(30, 230, 3), 0.4, -1, "paint")
        box = lidar_to_camera_boxes(np.array([[x, y, bottom + size[2] / 2, *size, street.heading]]), calib)
        x1, y1, x2, y2 = box2d_from_corners(box3d_corners(box), calib, image_shape)[0]
        if np.all(np.isfinite([x1, y1, x2, y2])) and x2 - x1 >= 1 and y2 - y1 >= 1:
            labels.append(Object3D("DontCare", -1, -1, -10, (x1, y1, x2, y2), -1, -1, -1, -1000, -1000, -1000, -10))
    return labels


def layout(rng, scene, calib, image_shape, held_out=False):
    """Build one street into `scene`: its labelled objects [(class, LiDAR box (7,), body shape)] and the
    DontCare labels. `held_out`: the objects use only the held-out body shapes (the test split's)."""
    street = Street(rng)
    scene.ground, scene.ground_reflectance = street.ground, GROUND_REFLECTANCE
    footprints = Footprints()
    sidewalks(rng, scene, street)
    frontage(rng, scene, street, footprints)
    street_furniture(rng, scene, street, footprints)
    objects = Objects(rng, scene, street, footprints, held_out)
    parked_rows(objects, street)
    traffic(objects, street)
    walkers(objects, street)
    dont_care = far_vehicles(rng, scene, street, calib, image_shape)
    return objects.placed, dont_care
