import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SAMPLE = Path(os.environ.get("KITTI_SAMPLE", REPO.parent / "shared" / "kitti_sample"))


@pytest.fixture(scope="session")
def sample_root():
    if not (SAMPLE / "training").is_dir():
        pytest.fail(f"the real KITTI sample frames are expected at {SAMPLE} (set KITTI_SAMPLE)")
    return SAMPLE


@pytest.fixture(scope="session")
def sample(sample_root):
    import kitti
    return kitti.Dataset(sample_root)


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory):
    """Ten synthetic frames, made once per test session."""
    from kitti import synth
    root = tmp_path_factory.mktemp("synth")
    synth.generate(root, 10, seed=7)
    return root
