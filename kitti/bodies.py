"""Body shapes of the five classes for synthetic KITTI: several parametric archetypes a class.

An archetype is a list of parts, each an oriented box given as (x0, x1, y0, y1, z0, z1) fractions
of the object's box (x along its length from the rear, y across, z up from the bottom) and a
material, and a size distribution (mean and sd of length, width, height in metres). Each drawn
object jitters its archetype's part boundaries, so no two objects share a shape.

Sizes: the class means are KITTI's (the training labels' means as published by F-PointNet's and
VoxelNet's anchor choices: car 3.88 x 1.63 x 1.53 m, van 5.08 x 1.90 x 2.21, truck 10.11 x 2.59 x
3.25, pedestrian 0.84 x 0.66 x 1.76, cyclist 1.76 x 0.60 x 1.74); the archetypes split each class
around its mean so the mixture's spread is that of KITTI's labels (car length sd 0.43 m in
F-PointNet's statistics; trucks from 6 m box trucks to 16 m articulated lorries).

Held out: the archetypes marked `held_out` are the only ones the test split's frames use, and train
and val never contain them, so test measures how the detector meets shapes it has not seen.
"""
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Archetype:
    name: str
    size: tuple          # ((l mean, l sd), (w mean, w sd), (h mean, h sd)) in metres
    parts: tuple         # ((x0, x1, y0, y1, z0, z1), material), fractions of the box
    weight: float = 1.0  # how often it is drawn among its class's archetypes of its split
    held_out: bool = False


def _wheels(*spans, height=0.3, inset=0.0):
    """Tyres across the body's width at the given length spans."""
    return tuple(((x0, x1, inset, 1 - inset, 0.0, height), "tyre") for x0, x1 in spans)


ARCHETYPES = {
    "Car": (
        Archetype("hatchback", ((3.45, 0.20), (1.60, 0.07), (1.50, 0.06)),
                  (((0, 1, 0, 1, 0.15, 0.52), "paint"), ((0.08, 0.70, 0.06, 0.94, 0.52, 0.88), "glass"),
                   ((0.10, 0.66, 0.08, 0.92, 0.88, 1), "paint")) + _wheels((0.10, 0.27), (0.75, 0.90)), 0.3),
        Archetype("sedan", ((3.95, 0.25), (1.64, 0.07), (1.45, 0.06)),
                  (((0, 1, 0, 1, 0.15, 0.50), "paint"), ((0.26, 0.74, 0.07, 0.93, 0.50, 0.88), "glass"),
                   ((0.30, 0.70, 0.08, 0.92, 0.88, 1), "paint")) + _wheels((0.12, 0.27), (0.74, 0.88)), 0.3),
        Archetype("estate", ((4.15, 0.25), (1.66, 0.07), (1.50, 0.06)),
                  (((0, 1, 0, 1, 0.15, 0.52), "paint"), ((0.04, 0.72, 0.06, 0.94, 0.52, 0.88), "glass"),
                   ((0.04, 0.68, 0.08, 0.92, 0.88, 1), "paint")) + _wheels((0.12, 0.26), (0.75, 0.89)), 0.2),
        Archetype("suv", ((4.05, 0.30), (1.76, 0.07), (1.72, 0.08)),
                  (((0, 1, 0, 1, 0.20, 0.60), "paint"), ((0.08, 0.76, 0.05, 0.95, 0.60, 0.90), "glass"),
                   ((0.08, 0.72, 0.06, 0.94, 0.90, 1), "paint")) + _wheels((0.11, 0.27), (0.73, 0.89), height=0.35), 0.2),
        Archetype("coupe", ((3.90, 0.25), (1.70, 0.07), (1.33, 0.05)),
                  (((0, 1, 0, 1, 0.14, 0.52), "paint"), ((0.30, 0.72, 0.09, 0.91, 0.52, 0.80), "glass"),
                   ((0.40, 0.66, 0.12, 0.88, 0.80, 1), "paint")) + _wheels((0.12, 0.28), (0.74, 0.89)), held_out=True),
        Archetype("mpv", ((4.05, 0.30), (1.72, 0.07), (1.68, 0.07)),
                  (((0, 1, 0, 1, 0.13, 0.48), "paint"), ((0.04, 0.90, 0.05, 0.95, 0.48, 0.90), "glass"),
                   ((0.04, 0.84, 0.06, 0.94, 0.90, 1), "paint")) + _wheels((0.10, 0.24), (0.77, 0.90)), held_out=True),
    ),
    "Van": (
        Archetype("panel van", ((4.90, 0.35), (1.90, 0.08), (2.15, 0.12)),
                  (((0, 0.80, 0, 1, 0.10, 1), "paint"), ((0.80, 1, 0.02, 0.98, 0.10, 0.55), "paint"),
                   ((0.80, 0.95, 0.05, 0.95, 0.55, 0.90), "glass")) + _wheels((0.08, 0.22), (0.76, 0.90), height=0.22)),
        Archetype("minibus", ((5.20, 0.35), (1.92, 0.08), (2.25, 0.12)),
                  (((0, 1, 0, 1, 0.10, 0.55), "paint"), ((0.04, 0.92, 0.02, 0.98, 0.55, 0.88), "glass"),
                   ((0.02, 0.86, 0.03, 0.97, 0.88, 1), "paint")) + _wheels((0.09, 0.22), (0.77, 0.90), height=0.2)),
        Archetype("high-roof van", ((5.50, 0.40), (1.95, 0.08), (2.55, 0.12)),
                  (((0, 0.82, 0, 1, 0.08, 1), "cargo"), ((0.82, 1, 0.03, 0.97, 0.08, 0.48), "paint"),
                   ((0.82, 0.96, 0.05, 0.95, 0.48, 0.78), "glass")) + _wheels((0.08, 0.20), (0.78, 0.90), height=0.18)),
        Archetype("microvan", ((4.30, 0.20), (1.72, 0.07), (1.95, 0.08)),
                  (((0, 1, 0, 1, 0.12, 0.50), "paint"), ((0.05, 0.98, 0.04, 0.96, 0.50, 0.86), "glass"),
                   ((0.03, 0.95, 0.04, 0.96, 0.86, 1), "paint")) + _wheels((0.10, 0.24), (0.78, 0.92), height=0.24),
                  held_out=True),
        Archetype("camper", ((5.80, 0.35), (2.10, 0.08), (2.80, 0.12)),
                  (((0, 0.72, 0, 1, 0.10, 1), "cargo"), ((0.72, 1, 0.04, 0.96, 0.10, 0.50), "paint"),
                   ((0.74, 0.96, 0.06, 0.94, 0.50, 0.74), "glass"), ((0.72, 0.90, 0.02, 0.98, 0.76, 0.98), "cargo"))
                  + _wheels((0.10, 0.21), (0.78, 0.89), height=0.17), held_out=True),
    ),
    "Truck": (
        Archetype("box truck", ((6.80, 0.50), (2.35, 0.10), (3.00, 0.18)),
                  (((0, 0.72, 0, 1, 0.15, 1), "cargo"), ((0.75, 1, 0.04, 0.96, 0.12, 0.62), "paint"),
                   ((0.77, 1, 0.06, 0.94, 0.62, 0.80), "glass")) + _wheels((0.08, 0.24), (0.78, 0.92), height=0.15)),
        Archetype("rigid lorry", ((9.30, 0.80), (2.50, 0.08), (3.40, 0.20)),
                  (((0, 0.78, 0, 1, 0.14, 1), "cargo"), ((0.80, 1, 0.03, 0.97, 0.12, 0.66), "paint"),
                   ((0.82, 1, 0.05, 0.95, 0.66, 0.86), "glass"))
                  + _wheels((0.06, 0.16), (0.18, 0.28), (0.82, 0.92), height=0.14)),
        Archetype("articulated lorry", ((14.2, 1.00), (2.55, 0.05), (3.70, 0.15)),
                  (((0, 0.74, 0, 1, 0.30, 1), "cargo"), ((0.74, 0.86, 0.20, 0.80, 0.08, 0.30), "frame"),
                   ((0.84, 1, 0.03, 0.97, 0.10, 0.62), "paint"), ((0.86, 1, 0.05, 0.95, 0.62, 0.82), "glass"))
                  + _wheels((0.03, 0.10), (0.11, 0.18), (0.80, 0.86), (0.90, 0.96), height=0.12)),
        Archetype("flatbed", ((8.20, 0.80), (2.45, 0.08), (2.90, 0.20)),
                  (((0, 0.76, 0, 1, 0.15, 0.34), "frame"), ((0.10, 0.55, 0.08, 0.92, 0.34, 0.62), "cargo"),
                   ((0.78, 1, 0.03, 0.97, 0.12, 0.72), "paint"), ((0.80, 1, 0.05, 0.95, 0.72, 1), "glass"))
                  + _wheels((0.06, 0.17), (0.80, 0.91), height=0.15), held_out=True),
        Archetype("tanker", ((11.5, 1.00), (2.50, 0.06), (3.40, 0.15)),
                  (((0, 0.75, 0.10, 0.90, 0.22, 0.98), "frame"), ((0, 0.75, 0, 1, 0.38, 0.82), "frame"),
                   ((0.78, 1, 0.03, 0.97, 0.10, 0.66), "paint"), ((0.80, 1, 0.05, 0.95, 0.66, 0.86), "glass"))
                  + _wheels((0.04, 0.12), (0.14, 0.22), (0.82, 0.91), height=0.14), held_out=True),
    ),
    "Pedestrian": (
        Archetype("standing", ((0.60, 0.10), (0.62, 0.08), (1.74, 0.09)),
                  (((0.30, 0.70, 0.12, 0.45, 0, 0.47), "trousers"), ((0.30, 0.70, 0.55, 0.88, 0, 0.47), "trousers"),
                   ((0.22, 0.78, 0.05, 0.95, 0.47, 0.84), "shirt"), ((0.32, 0.68, 0.32, 0.68, 0.86, 1), "skin"))),
        Archetype("walking", ((0.95, 0.15), (0.62, 0.08), (1.76, 0.09)),
                  (((0.02, 0.36, 0.15, 0.45, 0, 0.47), "trousers"), ((0.64, 0.98, 0.55, 0.85, 0, 0.47), "trousers"),
                   ((0.32, 0.68, 0.05, 0.95, 0.47, 0.84), "shirt"), ((0.38, 0.62, 0.32, 0.68, 0.86, 1), "skin"))),
        Archetype("carrying a bag", ((0.80, 0.12), (0.75, 0.10), (1.76, 0.09)),
                  (((0.30, 0.62, 0.20, 0.45, 0, 0.47), "trousers"), ((0.30, 0.62, 0.55, 0.78, 0, 0.47), "trousers"),
                   ((0.28, 0.70, 0.14, 0.86, 0.47, 0.84), "shirt"), ((0.36, 0.62, 0.36, 0.64, 0.86, 1), "skin"),
                   ((0.02, 0.28, 0.22, 0.78, 0.52, 0.80), "bag"))),
        Archetype("long coat", ((0.75, 0.10), (0.70, 0.08), (1.78, 0.09)),
                  (((0.32, 0.68, 0.25, 0.75, 0, 0.22), "trousers"), ((0.20, 0.80, 0.05, 0.95, 0.22, 0.84), "coat"),
                   ((0.34, 0.66, 0.34, 0.66, 0.86, 1), "skin")), held_out=True),
        Archetype("jogger", ((1.10, 0.15), (0.70, 0.08), (1.75, 0.09)),
                  (((0.0, 0.30, 0.20, 0.46, 0.05, 0.47), "trousers"), ((0.70, 1, 0.54, 0.80, 0, 0.47), "trousers"),
                   ((0.34, 0.66, 0.18, 0.82, 0.47, 0.84), "shirt"), ((0.40, 0.64, 0.36, 0.64, 0.86, 1), "skin"),
                   ((0.10, 0.90, 0.0, 0.16, 0.58, 0.72), "skin")), held_out=True),
    ),
    "Cyclist": (
        Archetype("city bike", ((1.75, 0.12), (0.60, 0.08), (1.76, 0.07)),
                  (((0, 0.38, 0.42, 0.58, 0, 0.40), "tyre"), ((0.62, 1, 0.42, 0.58, 0, 0.40), "tyre"),
                   ((0.20, 0.80, 0.44, 0.56, 0.30, 0.52), "frame"), ((0.30, 0.58, 0.20, 0.80, 0.25, 0.52), "trousers"),
                   ((0.30, 0.62, 0.12, 0.88, 0.52, 0.86), "shirt"), ((0.36, 0.56, 0.32, 0.68, 0.86, 1), "skin"))),
        Archetype("road bike", ((1.78, 0.10), (0.50, 0.06), (1.68, 0.07)),
                  (((0, 0.36, 0.44, 0.56, 0, 0.42), "tyre"), ((0.64, 1, 0.44, 0.56, 0, 0.42), "tyre"),
                   ((0.18, 0.82, 0.45, 0.55, 0.32, 0.55), "frame"), ((0.28, 0.55, 0.18, 0.82, 0.28, 0.58), "trousers"),
                   ((0.36, 0.80, 0.12, 0.88, 0.58, 0.84), "shirt"), ((0.72, 0.90, 0.30, 0.70, 0.80, 1), "skin"))),
        Archetype("mountain bike", ((1.80, 0.12), (0.66, 0.08), (1.72, 0.07)),
                  (((0, 0.38, 0.38, 0.62, 0, 0.42), "tyre"), ((0.62, 1, 0.38, 0.62, 0, 0.42), "tyre"),
                   ((0.20, 0.80, 0.42, 0.58, 0.30, 0.54), "frame"), ((0.30, 0.58, 0.18, 0.82, 0.26, 0.54), "trousers"),
                   ((0.32, 0.70, 0.10, 0.90, 0.54, 0.86), "shirt"), ((0.50, 0.70, 0.30, 0.70, 0.84, 1), "skin"))),
        Archetype("folding bike", ((1.45, 0.08), (0.58, 0.06), (1.70, 0.07)),
                  (((0.02, 0.30, 0.42, 0.58, 0, 0.26), "tyre"), ((0.70, 0.98, 0.42, 0.58, 0, 0.26), "tyre"),
                   ((0.15, 0.85, 0.44, 0.56, 0.20, 0.52), "frame"), ((0.32, 0.60, 0.18, 0.82, 0.22, 0.52), "trousers"),
                   ((0.30, 0.64, 0.10, 0.90, 0.52, 0.86), "shirt"), ((0.36, 0.58, 0.32, 0.68, 0.86, 1), "skin")),
                  held_out=True),
        Archetype("panniers", ((1.85, 0.10), (0.70, 0.07), (1.75, 0.07)),
                  (((0, 0.36, 0.44, 0.56, 0, 0.40), "tyre"), ((0.64, 1, 0.44, 0.56, 0, 0.40), "tyre"),
                   ((0.02, 0.32, 0.0, 1.0, 0.22, 0.48), "bag"), ((0.20, 0.80, 0.44, 0.56, 0.30, 0.52), "frame"),
                   ((0.34, 0.60, 0.20, 0.80, 0.26, 0.52), "trousers"), ((0.34, 0.66, 0.14, 0.86, 0.52, 0.86), "shirt"),
                   ((0.38, 0.58, 0.32, 0.68, 0.86, 1), "skin")), held_out=True),
    ),
}
PART_JITTER = 0.03      # each inner part boundary moves by up to this fraction of the box, per object
SIZE_CLIP = 2.5         # sizes are drawn within this many sds of the archetype's mean


def archetypes(name, held_out):
    """The archetypes of class `name` that frames of the test split (held_out) or of train and val use."""
    return [a for a in ARCHETYPES[name] if a.held_out == held_out]


def sample_body(rng, name, held_out):
    """(archetype, size (l, w, h), parts) of one object of class `name`: an archetype of its split drawn
    by weight, its size from the archetype's truncated normal, each inner part boundary jittered."""
    pool = archetypes(name, held_out)
    weights = np.array([a.weight for a in pool])
    arche = pool[rng.choice(len(pool), p=weights / weights.sum())]
    (lm, ls), (wm, ws), (hm, hs) = arche.size
    size = np.array([lm, wm, hm]) + np.array([ls, ws, hs]) * np.clip(rng.normal(size=3), -SIZE_CLIP, SIZE_CLIP)
    parts = []
    for bounds, material in arche.parts:
        b = np.array(bounds, float)
        inner = (b > 0) & (b < 1)
        b = np.where(inner, np.clip(b + rng.uniform(-PART_JITTER, PART_JITTER, 6), 0.01, 0.99), b)
        lo, hi = np.minimum(b[0::2], b[1::2]), np.maximum(b[0::2], b[1::2])
        parts.append((tuple(np.ravel(np.column_stack([lo, np.minimum(np.maximum(hi, lo + 0.02), 1)]))), material))
    return arche, size, parts


def add_parts(scene, x, y, z_bottom, size, yaw, parts, colours, reflectances, owner):
    """Put an object's parts into `scene`: its box of `size` (l, w, h) stands at (x, y) on z_bottom,
    turned by yaw; colours and reflectances map each part's material to its value."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    for (x0, x1, y0, y1, z0, z1), material in parts:
        local = np.array([(x0 + x1) / 2 - 0.5, (y0 + y1) / 2 - 0.5, (z0 + z1) / 2]) * size
        centre = (x + local[0] * cy - local[1] * sy, y + local[0] * sy + local[1] * cy, z_bottom + local[2])
        scene.add(centre, [(x1 - x0) * size[0], (y1 - y0) * size[1], abs(z1 - z0) * size[2]], yaw,
                  colours[material], reflectances[material], owner, material)
