"""Random and mutated velodyne, calibration and label files: the only failure is KittiFormatError."""
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

import kitti

from conftest import SAMPLE as SAMPLE_ROOT

SAMPLE = SAMPLE_ROOT / "training"
CALIB = (SAMPLE / "calib" / "000001.txt").read_bytes() if SAMPLE.is_dir() else b"P2: 1\n"
LABEL = (SAMPLE / "label_2" / "000001.txt").read_bytes() if SAMPLE.is_dir() else b"Car 0 0 0\n"
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def mutate(data, edits):
    data = bytearray(data)
    for position, value in edits:
        if data:
            data[position % len(data)] = value
    return bytes(data)


def read_with(reader, data, suffix):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"000000{suffix}"
        path.write_bytes(data)
        try:
            return reader(path)
        except kitti.KittiFormatError as err:
            assert path.name in str(err)
            return None


edits = st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=12)


@FUZZ
@given(st.binary(max_size=400))
def test_random_velodyne(data):
    points = read_with(kitti.read_velodyne, data, ".bin")
    if points is not None:
        assert points.shape == (len(data) // 16, 4) and points.dtype == np.float32


@FUZZ
@given(st.binary(max_size=600), edits)
def test_random_and_mutated_calibration(data, changes):
    for blob in (data, mutate(CALIB, changes)):
        calib = read_with(kitti.Calibration.from_file, blob, ".txt")
        if calib is not None:
            assert calib.P2.shape == (3, 4) and np.isfinite(calib.P2).all()


@FUZZ
@given(st.binary(max_size=600), edits, st.booleans())
def test_random_and_mutated_labels(data, changes, need_score):
    for blob in (data, mutate(LABEL, changes)):
        objects = read_with(lambda p: kitti.read_labels(p, need_score=need_score), blob, ".txt")
        for obj in objects or []:
            assert len(obj.box3d) == 7 and np.isfinite(obj.box3d).all()
