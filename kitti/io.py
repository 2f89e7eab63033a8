"""Readers and writers for KITTI velodyne scans, images and object labels, and the atomic
writes every output goes through."""
import csv
from dataclasses import dataclass
from io import StringIO
from pathlib import Path
import difflib
import os
import re
import uuid
import warnings

import numpy as np

from .errors import KittiFormatError

FRAME_ID = re.compile(r"^[0-9]{6}$")
REFLECTANCE_OUTLIERS = 0.01    # share of a scan's points with reflectance outside [0, 1] that makes it not KITTI's
# the object benchmark's label types (its devkit's readme); a ground-truth line of another type is a mistake
KITTI_TYPES = ("Car", "Van", "Truck", "Pedestrian", "Person_sitting", "Cyclist", "Tram", "Misc", "DontCare")


def check_frame_id(frame_id):
    """A KITTI frame id is exactly six digits; anything else (paths, short ids) is refused."""
    frame_id = str(frame_id)
    if not FRAME_ID.match(frame_id):
        raise ValueError(f"frame id {frame_id!r} is not six digits (expected e.g. '000123')")
    return frame_id


def read_velodyne(path, max_points=None):
    """(N, 4) float32 x, y, z, reflectance in the LiDAR frame; with `max_points`, only the first
    ones (a quick check of a file's format). A scan whose reflectance is not KITTI's [0, 1] (the
    mark of a float64 file, a missing column, or 0-255 intensity) is refused; points with NaN
    or infinite values are the reader's to drop."""
    path = Path(path)
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            raw = f.read(-1 if max_points is None else 16 * max_points)
    except OSError as err:
        raise KittiFormatError(path, f"cannot read velodyne scan: {err.strerror}") from None
    if size == 0:                       # a KITTI scan holds 100,000 points or more: a copy that did not finish
        raise KittiFormatError(path, "velodyne scan is empty (0 bytes): copy or unzip it again")
    if size % 16:
        raise KittiFormatError(path, f"velodyne scan is {size} bytes, not a multiple of 16 "
                                     "(4 float32 per point: x, y, z, reflectance)")
    points = np.frombuffer(raw, dtype="<f4").reshape(-1, 4).astype(np.float32)
    outside = np.count_nonzero((points[:, 3] < 0) | (points[:, 3] > 1))
    if outside > REFLECTANCE_OUTLIERS * len(points):
        raise KittiFormatError(path, f"{outside} of {len(points)} points{' read' if max_points else ''} have a "
                                     "reflectance outside [0, 1], as KITTI's scans never do: written as float64, "
                                     "without the reflectance column, or with intensity in 0-255 (divide it by 255)?")
    return points


def read_image(path):
    """(H, W, 3) uint8 RGB."""
    import cv2
    path = Path(path)
    data = np.fromfile(path, dtype=np.uint8) if path.is_file() else None
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data is not None and data.size else None
    if image is None:
        raise KittiFormatError(path, "cannot read image (missing, empty, cut short or not a PNG/JPEG)")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


@dataclass
class Object3D:
    """One line of a KITTI label or result file (camera frame, metres, radians)."""
    type: str
    truncation: float
    occlusion: int
    alpha: float
    box2d: tuple  # x1, y1, x2, y2 in pixels
    h: float
    w: float
    l: float
    x: float
    y: float
    z: float
    ry: float
    score: float = None

    @property
    def box3d(self):
        """[x, y, z, h, w, l, ry]: bottom centre in the rectified camera frame."""
        return np.array([self.x, self.y, self.z, self.h, self.w, self.l, self.ry], dtype=np.float64)

    def to_line(self):
        fields = [self.type, f"{self.truncation:.2f}", str(int(self.occlusion)), f"{self.alpha:.2f}",
                  *(f"{v:.2f}" for v in self.box2d),
                  *(f"{v:.2f}" for v in (self.h, self.w, self.l, self.x, self.y, self.z, self.ry))]
        if self.score is not None:   # all the digits: VoxelNet's scores crowd near 1, and 4 decimals tie them
            fields.append(f"{self.score:.12g}")
        return " ".join(fields)


def parse_label_line(text, path, line_no, need_score=False, types=None):
    fields = text.split()
    if not 15 <= len(fields) <= 16:
        raise KittiFormatError(path, f"{len(fields)} fields, expected 15 (16 with a score)", line_no)
    if types is not None and fields[0] not in types:
        close = difflib.get_close_matches(fields[0], types, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise KittiFormatError(path, f"unknown object type {fields[0]!r}{hint}, expected one of {', '.join(types)}",
                               line_no)
    if need_score and len(fields) < 16:
        raise KittiFormatError(path, "no score column: a result line needs 16 fields, score last", line_no)
    try:
        values = [float(v) for v in fields[1:16]]
    except ValueError:
        bad = next(v for v in fields[1:16] if not _is_float(v))
        raise KittiFormatError(path, f"non-numeric field {bad!r}", line_no) from None
    if not np.all(np.isfinite(values)):
        raise KittiFormatError(path, "non-finite number", line_no)
    return Object3D(type=fields[0], truncation=values[0], occlusion=int(values[1]), alpha=values[2],
                    box2d=tuple(values[3:7]), h=values[7], w=values[8], l=values[9],
                    x=values[10], y=values[11], z=values[12], ry=values[13],
                    score=values[14] if len(values) > 14 else None)


def _is_float(text):
    try:
        float(text)
        return True
    except ValueError:
        return False


def read_labels(path, need_score=False, types=None):
    """list[Object3D] from a label (15 fields) or result (16 fields) file; with `types`, a line
    of any other type is refused (ground truth: `KITTI_TYPES`)."""
    path = Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise KittiFormatError(path, "not a text file") from None
    except OSError as err:
        raise KittiFormatError(path, f"cannot read labels: {err.strerror}") from None
    return [parse_label_line(line, path, n, need_score, types)
            for n, line in enumerate(text.splitlines(), 1) if line.strip()]


def write_atomic(path, write):
    """Run `write(tmp)` on a new file beside `path`, then rename it into place: never a
    half-written file, and the old one stays when `write` fails. The temporary's name ends
    with `path`'s own, for writers that go by the suffix (Keras' .weights.h5, savefig)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}-{path.name}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path, data):
    write_atomic(path, lambda tmp: tmp.write_bytes(data))


def write_text_atomic(path, text):
    write_atomic(path, lambda tmp: tmp.write_text(text))


def write_png_atomic(path, image):
    """An RGB (H, W, 3) uint8 image as PNG."""
    import cv2
    ok, png = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"{path}: OpenCV could not encode the {image.shape} image as PNG")
    write_bytes_atomic(path, png.tobytes())


def save_figure_atomic(fig, path, **savefig):
    """A Matplotlib figure, in the format of `path`'s suffix."""
    write_atomic(path, lambda tmp: fig.savefig(tmp, **savefig))


def write_labels(path, objects):
    """15 fields per object, 16 when it has a score."""
    write_text_atomic(path, "".join(o.to_line() + "\n" for o in objects))


def write_csv_atomic(path, rows, fields=None):
    """Rows (dicts) as CSV, written atomically; `fields` default the first row's keys."""
    buffer = StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fields or (list(rows[0]) if rows else ["epoch"]))
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(path, buffer.getvalue())


def read_csv(path):
    """The rows of a CSV file as dicts; none where it does not exist (a run not begun)."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def finite_points(points, where):
    """The points of a cloud whose every value is finite; the others dropped with a warning naming `where`."""
    ok = np.isfinite(points).all(1)
    if not ok.all():
        warnings.warn(f"{where}: dropped {int((~ok).sum())} points with NaN or infinite values", stacklevel=2)
    return points[ok]
