import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from filelock import FileLock

REPO = Path(__file__).resolve().parents[1]
SAMPLE = Path(os.environ.get("KITTI_SAMPLE", REPO.parent / "shared" / "kitti_sample"))


def trains(fixture):
    """Under @pytest.fixture: the fixture trains a model in a subprocess, so every test that uses it,
    itself or through another fixture, is `slow` (python -m pytest -m "not slow" is the quick subset
    to run while working; CI runs everything)."""
    fixture.trains_a_model = True
    return fixture


def uses_a_training_fixture(item):
    closure = getattr(item, "_fixtureinfo", None)
    return closure is not None and any(getattr(d.func, "trains_a_model", False)
                                       for defs in closure.name2fixturedefs.values() for d in defs)


def native_bf16():
    """Skip a bf16 agreement test where the CPU emulates bf16 (no AMX, no AVX-512 BF16): its kernels
    round differently there, and `--precision auto` trains and infers in fp32 on such a CPU."""
    from kitti.hardware import cpu_precision
    if cpu_precision() != "bf16":
        pytest.skip("this CPU emulates bf16 (no AMX or AVX-512 BF16): --precision auto uses fp32 here")


# The longest files first (measured: docs/performance.md), so that the two test workers (pyproject.toml: a
# file to each, in this order) finish together instead of one starting a long fixture when the other
# is nearly done.
LONGEST_FILES_FIRST = ("test_fused_system.py", "test_notebooks.py", "test_fusion.py", "test_voxelnet_train.py",
                       "test_classifier.py", "test_distribute.py")


def pytest_collection_modifyitems(items):
    for item in items:
        if uses_a_training_fixture(item) or item.get_closest_marker("long"):
            item.add_marker(pytest.mark.slow)
    rank = {name: k for k, name in enumerate(LONGEST_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))       # stable: the rest keep their order


@pytest.fixture(scope="session")
def sample_root():
    """The six real KITTI frames. Without them a test that needs them is skipped (set KITTI_SAMPLE
    to their folder); under CI=true their absence fails the run instead."""
    if not (SAMPLE / "training").is_dir():
        message = f"the six real KITTI sample frames are not at {SAMPLE}: set KITTI_SAMPLE to their folder"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    return SAMPLE


@pytest.fixture(scope="session")
def sample(sample_root):
    import kitti
    return kitti.Dataset(sample_root)


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory):
    """Ten synthetic frames, made once per test run."""
    from kitti import synth
    root = tmp_path_factory.mktemp("synth")
    synth.generate(root, 10, seed=7)
    return root


@pytest.fixture(scope="session")
def digits_folder(tmp_path_factory):
    """Real images, offline: scikit-learn's 8x8 scans of handwritten digits (5 classes x 60),
    enlarged to 32x32, as an ImageNet-style folder."""
    import cv2
    import numpy as np
    from sklearn.datasets import load_digits
    root = tmp_path_factory.mktemp("digits")
    digits = load_digits()
    for label in range(5):
        (root / f"digit{label}").mkdir()
        images = digits.images[digits.target == label][:60]
        for k, img in enumerate(images):
            big = cv2.resize((img * 255 / 16).astype(np.uint8), (32, 32), interpolation=cv2.INTER_NEAREST)
            cv2.imwrite(str(root / f"digit{label}" / f"{k:03d}.png"), np.dstack([big] * 3))
    return root


def run_module(*args, timeout=900):
    """python -m MODULE ARGS in a subprocess from the repository root (a crash fails one test)."""
    env = dict(os.environ, TF_CPP_MIN_LOG_LEVEL="2")
    return subprocess.run([sys.executable, "-m", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout, env=env)


# What TensorFlow's C++ side writes to stderr as it starts, whatever TF_CPP_MIN_LOG_LEVEL says, on some
# CPUs and builds (the oneDNN notice on AVX-512 CPUs, a CUDA build's cuInit failure without a GPU):
# its own lines, not the command's.
TENSORFLOW_LOG = re.compile(r"[IWEF]\d{4} [\d:.]+ +\d+ \S+:\d+\] |WARNING: All log messages before "
                            r"absl::InitializeLog\(\)|=== Source Location Trace: ===|external/\S+:\d+$")


def stderr_lines(proc):
    """The command's own lines on stderr."""
    return [line for line in proc.stderr.strip().splitlines() if line.strip() and not TENSORFLOW_LOG.match(line)]


FRAMEWORKS = ("tensorflow", "keras", "torch", "torchvision", "fastai")


def run_without_frameworks(args, timeout=120):
    """python ARGS (`-m MODULE ...` or `SCRIPT ...`) from the repository root with the frameworks
    unimportable (None in sys.modules): what a command says before it would load one (a second or
    two on a laptop, 10-30 s on a 2-core CPU); loading one fails with ModuleNotFoundError."""
    args = [str(a) for a in args]
    block = f"import runpy, sys; sys.modules.update(dict.fromkeys({FRAMEWORKS!r})); "
    if args[0] == "-m":
        code, args = block + f"runpy.run_module({args[1]!r}, run_name='__main__', alter_sys=True)", args[2:]
    else:
        code, args = block + f"sys.argv[0] = {args[0]!r}; runpy.run_path({args[0]!r}, run_name='__main__')", args[1:]
    return subprocess.run([sys.executable, "-c", code, *args], cwd=REPO, capture_output=True, text=True, timeout=timeout)


def fusion_cli(*args):
    """python fusion.py ARGS in a subprocess from the repository root."""
    return subprocess.run([sys.executable, "fusion.py", *map(str, args)], cwd=REPO, capture_output=True, text=True,
                          timeout=600)


def built_once(tmp_path_factory, worker_id, name, build):
    """The folder `build(folder)` fills, built once a test run: under pytest-xdist the first worker to ask
    builds it while another that asks waits on a file lock, then both use it (a build that fails leaves
    no mark, so the next to ask builds it again and fails with its own message)."""
    if worker_id == "master":                                 # one process: nothing to share
        folder = tmp_path_factory.mktemp(name)
        build(folder)
        return folder
    folder = tmp_path_factory.getbasetemp().parent / name       # the test run's, shared by its workers
    with FileLock(f"{folder}.lock"):
        if not (folder / ".built").is_file():
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir()
            build(folder)
            (folder / ".built").touch()
    return folder


@pytest.fixture(scope="session")
@trains
def small_run(sample_root, tmp_path_factory, worker_id):
    """The `small` VoxelNet trained for 8 epochs on the six real sample frames (once for both test workers)."""
    return built_once(tmp_path_factory, worker_id, "small_voxelnet", lambda folder: train_small(sample_root, folder / "run")) / "run"


def train_small(sample_root, out):
    proc = run_module("voxelnet_keras.train", "--config", "small", "--data-root", str(sample_root), "--split",
                      "sample", "--val-split", "sample", "--out", str(out), "--epochs", "8", "--batch-size", "2",
                      "--no-augment")
    assert proc.returncode == 0, proc.stderr[-3000:]


@pytest.fixture(scope="session")
@trains
def sample_classifier(sample_root, tmp_path_factory):
    """A ResNet-18 (random start) trained on the crops of the six sample frames."""
    crops = tmp_path_factory.mktemp("sample_crops")
    assert run_module("resnet_fastai.crops", "--data-root", str(sample_root), "--split", "sample",
                      "--out", str(crops)).returncode == 0
    out = tmp_path_factory.mktemp("sample_classifier")
    proc = run_module("resnet_fastai.train", "--crops", str(crops), "--out", str(out), "--arch", "resnet18",
                      "--no-pretrained", "--stage1-epochs", "3", "--stage2-epochs", "1", "--batch-size", "4",
                      "--presize", "48", "--size", "32", "--lr-find-iters", "10", "--workers", "0")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


@pytest.fixture
def unzipped_root(sample_root, tmp_path):
    """The sample frames in a root as KITTI's zips leave it: training/ and testing/ (no labels), no ImageSets/."""
    for part in ("training", "testing"):
        for kind in ("velodyne", "image_2", "calib", "label_2"):
            (tmp_path / part / kind).mkdir(parents=True)
            for f in (sample_root / "training" / kind).iterdir():
                if part == "training" or kind != "label_2":
                    (tmp_path / part / kind / f.name).symlink_to(f)
    return tmp_path


# Frame ids of KITTI's standard splits (kitti/splits): 000123 is the one the README fuses.
OFFICIAL_TRAIN_IDS = ("000000", "000003", "000007", "000123")
OFFICIAL_VAL_IDS = ("000001", "000002", "000004", "000005")


@pytest.fixture(scope="session")
def official_root(tmp_path_factory):
    """Synthetic frames laid out exactly as KITTI's object zips unpack: training/ (velodyne, image_2, calib,
    label_2) under ids of the standard train and val splits, testing/ without labels, no ImageSets/."""
    from kitti import synth
    root = tmp_path_factory.mktemp("kitti_unzipped")
    for kind in ("velodyne", "image_2", "calib", "label_2"):
        (root / "training" / kind).mkdir(parents=True)
    for frame in OFFICIAL_TRAIN_IDS + OFFICIAL_VAL_IDS:
        synth.write_frame(root / "training", frame, seed=11)
    for kind in ("velodyne", "image_2", "calib"):
        (root / "testing" / kind).mkdir(parents=True)
        for frame in ("000000", "000001"):
            suffix = {"velodyne": ".bin", "image_2": ".png", "calib": ".txt"}[kind]
            (root / "testing" / kind / f"{frame}{suffix}").write_bytes((root / "training" / kind / f"{frame}{suffix}").read_bytes())
    return root
