"""VoxelNet end to end: shapes at the paper grid, a bf16 training step at the paper grid (in a
subprocess, so a crash fails a test), a short run whose loss falls, predictions, bad input."""
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
import numpy as np
import pytest

import kitti

REPO = Path(__file__).resolve().parents[1]


from conftest import run_module as run


def history(run_dir):
    with open(Path(run_dir) / "history.csv") as f:
        return list(csv.DictReader(f))


def test_output_shapes_at_paper_grid(sample):
    import tensorflow as tf
    from voxelnet_keras.config import load_config
    from voxelnet_keras.model import build_model
    from voxelnet_keras.voxelize import voxelize
    config = load_config("paper")
    points, calib = sample.velodyne("000001"), sample.calib("000001")
    v = voxelize(points[kitti.fov_mask(points, calib, (375, 1242))], config)
    score, regression = build_model(config)({k: tf.constant(x[None]) for k, x in v.items()})
    assert score.shape == (1, 200, 176, 2) and regression.shape == (1, 200, 176, 14)
    assert np.isfinite(score.numpy()).all()


@pytest.fixture(scope="module")
def one_frame_split(tmp_path_factory):
    path = tmp_path_factory.mktemp("split") / "one.txt"
    path.write_text("000001\n")
    return path


def test_bf16_training_step_at_paper_grid(sample_root, one_frame_split, tmp_path):
    proc = run("voxelnet_keras.train", "--config", "paper", "--data-root", str(sample_root), "--split",
               str(one_frame_split), "--out", str(tmp_path / "run"), "--epochs", "1", "--batch-size", "1",
               "--precision", "bf16", "--no-augment")
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr[-2000:]}"
    row = history(tmp_path / "run")[0]
    assert np.isfinite(float(row["loss"])) and float(row["loss"]) > 0


def test_short_run_loss_falls_and_writes_outputs(small_run):
    rows = history(small_run)
    assert [int(r["epoch"]) for r in rows] == list(range(1, 9))
    first, last = float(rows[0]["loss"]), float(rows[-1]["loss"])
    assert last < 0.6 * first, (first, last)
    assert float(rows[-1]["val_loss"]) < float(rows[0]["val_loss"])
    for name in ("voxelnet.weights.h5", "history.csv", "loss.png", "config.json", "tensorboard"):
        assert (small_run / name).exists(), name


def test_learning_rate_schedule_is_the_papers_stretched_to_the_run():
    from voxelnet_keras.config import load_config
    from voxelnet_keras.train import learning_rate
    train = load_config("paper")["train"]
    rates = [learning_rate(train, e, 35) for e in range(1, 36)]
    assert rates == [0.01] * 30 + [0.001] * 5                   # paper 2.2
    rates = [learning_rate(train, e, 50) for e in range(1, 51)]
    assert rates == [0.01] * 43 + [0.001] * 7                   # 30/35 of 50 epochs = 42.9
    assert learning_rate(train, 137, 160) == 0.01 and learning_rate(train, 138, 160) == 0.001


def test_predict_writes_kitti_results(small_run, sample_root, tmp_path):
    out = tmp_path / "pred"
    proc = run("voxelnet_keras.predict", "--weights", str(small_run / "voxelnet.weights.h5"), "--config", "small",
               "--data-root", str(sample_root), "--split", "sample", "--out", str(out), "--score-threshold", "0.05")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "median ms per frame" in proc.stdout
    files = sorted(out.glob("*.txt"))
    assert [f.stem for f in files] == [f"{i:06d}" for i in range(6)]
    objects = [o for f in files for o in kitti.read_labels(f, need_score=True)]
    assert objects and all(o.type == "Object" and 0 <= o.score <= 1 for o in objects)
    for f in files:
        for line in f.read_text().splitlines():
            assert len(line.split()) == 16


def test_empty_cloud_gives_zero_detections(small_run):
    from voxelnet_keras.config import load_config
    from voxelnet_keras.predict import Detector
    detector = Detector(load_config("small"), small_run / "voxelnet.weights.h5")
    calib = kitti.Calibration(np.eye(3, 4), np.eye(3), np.eye(3, 4))
    for points in (np.zeros((0, 4), np.float32), np.array([[-30.0, 0, 0, 0.5]], np.float32)):
        boxes, scores, objects = detector.detect_points(points, calib, (375, 1242))
        assert len(boxes) == 0 and objects == []


def test_nan_loss_stops_and_keeps_last_good_checkpoint(sample_root, tmp_path):
    # From epoch 2 the learning rate is absurd: the weights blow up and the loss turns non-finite.
    config = tmp_path / "explode.json"
    config.write_text(json.dumps({"base": "small", "name": "explode",
                                  "train": {"epochs": 3, "lr_drop_epoch": 1,
                                            "learning_rate_after_drop": 1e12}}))
    proc = run("voxelnet_keras.train", "--config", str(config), "--data-root", str(sample_root), "--split", "sample",
               "--out", str(tmp_path / "run"), "--epochs", "3", "--batch-size", "2", "--no-augment")
    assert proc.returncode != 0 and "loss became" in proc.stderr and "epoch 2" in proc.stderr
    assert [int(r["epoch"]) for r in history(tmp_path / "run")] == [1]
    from voxelnet_keras.config import load_config
    from voxelnet_keras.model import build_model
    model = build_model(load_config(str(config)))
    model.load_weights(tmp_path / "run" / "voxelnet.weights.h5")        # epoch 1's, intact
    assert all(np.isfinite(w.numpy()).all() for w in model.weights)


def test_other_config_in_same_out_is_refused(sample_root, small_run):
    proc = run("voxelnet_keras.train", "--config", "paper", "--data-root", str(sample_root), "--split", "sample",
               "--out", str(small_run), "--epochs", "1")
    assert proc.returncode != 0 and "--overwrite" in proc.stderr


def test_kill_9_then_resume_holds_every_epoch_once(sample_root, tmp_path):
    import signal
    import time
    args = [sys.executable, "-m", "voxelnet_keras.train", "--config", "small", "--data-root", str(sample_root),
            "--split", "sample", "--out", str(tmp_path / "run"), "--epochs", "5", "--batch-size", "2", "--no-augment"]
    proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None:
        if (tmp_path / "run" / "history.csv").is_file() and len(history(tmp_path / "run")) >= 2:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done_before = len(history(tmp_path / "run"))
    assert 2 <= done_before < 5
    resumed = run(*args[2:])
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"resuming {tmp_path / 'run'} after epoch" in resumed.stdout
    assert [int(r["epoch"]) for r in history(tmp_path / "run")] == [1, 2, 3, 4, 5]
