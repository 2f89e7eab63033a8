"""KITTI calibration: LiDAR -> rectified camera 0 -> image_2."""
from pathlib import Path

import numpy as np

from .errors import KittiFormatError

REQUIRED = {"P2": 12, "R0_rect": 9, "Tr_velo_to_cam": 12}


class Calibration:
    """P2 (3x4), R0 (3x3), V2C (3x4); every transform takes and returns (N, 3) or (N, 2) arrays."""

    def __init__(self, P2, R0, V2C):
        self.P2 = np.asarray(P2, dtype=np.float64).reshape(3, 4)
        self.R0 = np.asarray(R0, dtype=np.float64).reshape(3, 3)
        self.V2C = np.asarray(V2C, dtype=np.float64).reshape(3, 4)
        # velo -> rect is R0_rect @ Tr_velo_to_cam, as a 4x4 rigid transform.
        self.velo_to_rect_4x4 = np.eye(4)
        self.velo_to_rect_4x4[:3] = self.R0 @ self.V2C
        self.rect_to_velo_4x4 = np.linalg.inv(self.velo_to_rect_4x4)

    @classmethod
    def from_file(cls, path):
        path = Path(path)
        try:
            lines = path.read_text().splitlines()
        except (OSError, UnicodeDecodeError) as err:
            raise KittiFormatError(path, f"cannot read calibration: {err}") from None
        found, keys = {}, set()
        for n, line in enumerate(lines, 1):
            if ":" not in line:
                continue
            key, values = line.split(":", 1)
            key = key.strip()
            keys.add(key)
            if key not in REQUIRED:
                continue
            if key in found:
                raise KittiFormatError(path, f"{key} given twice (expected each of {', '.join(REQUIRED)} once)", n)
            try:
                numbers = np.array([float(v) for v in values.split()])
            except ValueError:
                raise KittiFormatError(path, f"{key} holds a non-numeric value", n) from None
            if numbers.size != REQUIRED[key] or not np.all(np.isfinite(numbers)):
                raise KittiFormatError(path, f"{key} has {numbers.size} values, expected {REQUIRED[key]} "
                                             "finite numbers", n)
            found[key] = numbers
        missing = [k for k in REQUIRED if k not in found]
        if missing:
            raw = ("; R: and T: lines are KITTI raw's calib_velo_to_cam.txt, not the object benchmark's "
                   "calib/<id>.txt" if {"R", "T"} <= keys else "")
            raise KittiFormatError(path, f"missing {', '.join(missing)} (expected lines 'P2: ...', "
                                         f"'R0_rect: ...', 'Tr_velo_to_cam: ...'{raw})")
        try:
            return cls(found["P2"], found["R0_rect"], found["Tr_velo_to_cam"])
        except np.linalg.LinAlgError:
            raise KittiFormatError(path, "R0_rect @ Tr_velo_to_cam is not an invertible transform") from None

    @staticmethod
    def _affine(matrix, points):
        """matrix (3, 4) applied to (N, 3) points: points @ M[:, :3].T + M[:, 3]."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return points @ matrix[:, :3].T + matrix[:, 3]

    def velo_to_rect(self, points):
        return self._affine(self.velo_to_rect_4x4[:3], points)

    def rect_to_velo(self, points):
        return self._affine(self.rect_to_velo_4x4[:3], points)

    def rect_to_image(self, points):
        """(N, 2) pixel coordinates; points must be in front of the camera (z > 0)."""
        uvw = self._affine(self.P2, points)
        return uvw[:, :2] / uvw[:, 2:3]

    def velo_to_image_homogeneous(self, points):
        """(N, 3) [u w, v w, w] of LiDAR points, w the depth along image_2's optical axis: one
        3 x 4 product (P2 R0 Tr_velo_to_cam) for what velo_to_rect and rect_to_image do, with the depth kept."""
        return self._affine(self.P2 @ self.velo_to_rect_4x4, points)
