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


@pytest.mark.slow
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


def test_vfe_runs_in_float32_under_bf16(sample):
    """bfloat16 would round the absolute coordinates (a 0.5 m step at 64 m) before the first VFE."""
    import keras
    import tensorflow as tf
    from voxelnet_keras.config import load_config
    from voxelnet_keras.model import build_model
    from voxelnet_keras.voxelize import voxelize
    config = load_config("small")
    points, calib = sample.velodyne("000001"), sample.calib("000001")
    v = voxelize(points[kitti.fov_mask(points, calib, (375, 1242))], config)
    keras.mixed_precision.set_dtype_policy("mixed_bfloat16")
    try:
        model = build_model(config)
        inputs = {k: tf.constant(x[None]) for k, x in v.items()}
        point_mask = tf.range(v["features"].shape[1])[None, None] < inputs["num_points"][..., None]
        vfe_out = model.feature_net(tf.cast(inputs["features"], tf.float32), point_mask)
        score, _ = model(inputs)
    finally:
        keras.mixed_precision.set_dtype_policy("float32")
    assert model.feature_net.compute_dtype == "float32" and vfe_out.dtype == tf.float32
    assert all(layer.compute_dtype == "float32" for layer in model.feature_net.vfes)
    assert model.rpn.blocks[0][0].compute_dtype == "bfloat16"           # the rest stays bf16
    assert np.isfinite(score.numpy()).all()


def test_validation_and_inference_use_the_same_batchnorm_statistics(small_run, sample_root):
    """The last epoch's val_loss, recomputed from the saved weights as the Detector runs them (in the
    precision the run trained and validated in: bf16 where the CPU has it)."""
    from voxelnet_keras.data import FrameSource, tf_dataset
    from voxelnet_keras.loss import voxelnet_loss
    from voxelnet_keras.predict import Detector
    config = json.loads((small_run / "config.json").read_text())
    precision = json.loads((small_run / "run.json").read_text())["precision"]
    detector = Detector(config, small_run / "voxelnet.weights.h5", precision)
    source = FrameSource(sample_root, config)
    losses = []
    for batch in tf_dataset(source, source.data.ids("sample"), 1):
        score, regression = detector.forward({k: batch[k] for k in ("features", "coords", "num_points")})
        losses.append(float(voxelnet_loss(score, regression, batch["labels"], batch["residuals"], config)[0]))
    assert np.mean(losses) == pytest.approx(float(history(small_run)[-1]["val_loss"]), rel=1e-4)


def test_the_input_pipeline_runs_no_autotuning_thread(sample_root):
    """tf.data's autotuning thread, asleep for up to 60 s between rounds, held up the end of each
    epoch's iterator until it woke: every epoch ran to 20.5, 41, 82 or 142 s."""
    from voxelnet_keras.config import load_config
    from voxelnet_keras.data import FrameSource, tf_dataset
    source = FrameSource(sample_root, load_config("small"))
    dataset = tf_dataset(source, source.data.ids("sample")[:1], 1)
    assert dataset.options().autotune.enabled is False
    assert next(iter(dataset))["features"].shape[0] == 1


@pytest.fixture(scope="module")
def one_frame_split(tmp_path_factory):
    path = tmp_path_factory.mktemp("split") / "one.txt"
    path.write_text("000001\n")
    return path


@pytest.mark.slow
def test_bf16_training_step_at_paper_grid(sample_root, one_frame_split, tmp_path):
    proc = run("voxelnet_keras.train", "--config", "paper", "--data-root", str(sample_root), "--split",
               str(one_frame_split), "--out", str(tmp_path / "run"), "--epochs", "1", "--batch-size", "1",
               "--precision", "bf16", "--no-augment")
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr[-2000:]}"
    row = history(tmp_path / "run")[0]
    assert np.isfinite(float(row["loss"])) and float(row["loss"]) > 0
    assert json.loads((tmp_path / "run" / "run.json").read_text())["precision"] == "bf16"   # over the config's fp32


@pytest.mark.slow
def test_a_run_without_precision_records_what_the_rule_gives_here(sample_root, one_frame_split, tmp_path):
    """`train --config demo` without --precision: the config's `auto`, resolved by the CPU rule
    (kitti.hardware) and recorded as resolved."""
    from kitti.hardware import cpu_precision
    proc = run("voxelnet_keras.train", "--config", "demo", "--data-root", str(sample_root), "--split",
               str(one_frame_split), "--out", str(tmp_path / "run"), "--epochs", "1", "--no-augment")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads((tmp_path / "run" / "run.json").read_text())["precision"] == cpu_precision()


def test_a_precision_the_config_cannot_have_is_named(tmp_path):
    from voxelnet_keras.config import load_config, training_precision
    config = load_config("small")
    assert training_precision(config) == "auto" and training_precision(config, "fp16") == "fp16"
    (tmp_path / "p.json").write_text(json.dumps({"base": "small", "train": {"precision": "bf61"}}))
    with pytest.raises(ValueError, match="p.json: config key 'train.precision' is 'bf61'; one of fp32, bf16, fp16, "
                                         "auto"):
        load_config(tmp_path / "p.json")


def older(config, version):
    """`config` as the code of `version` wrote it: without the keys added since."""
    from voxelnet_keras.config import ADDED_AFTER, VERSION
    config = json.loads(json.dumps(config))
    for v in range(version, VERSION):
        for section, keys in ADDED_AFTER[v].items():
            if isinstance(keys, dict):
                for key in keys:
                    del config[section][key]
            else:
                del config[section]
    if version == 1:
        del config["version"]
    else:
        config["version"] = version
    return config


def test_an_older_run_config_is_upgraded_in_one_place_or_refused(tmp_path):
    """A run's config.json of version 1 (before the "version" key), 2 or 3 lacks the keys added since:
    each takes the value that code used; a config of an unknown version, or lacking another key, is refused."""
    from voxelnet_keras.config import VERSION, load_config
    (tmp_path / "config.json").write_text(json.dumps(older(load_config("demo"), 1)))
    upgraded = load_config(str(tmp_path / "config.json"))
    assert upgraded["version"] == VERSION == 6
    assert not any(upgraded["augment"]["paste"].values())
    assert upgraded["train"]["precision"] == "fp32" and upgraded["train"]["optimizer"] == "sgd"
    assert upgraded["loss"]["classification"] == "eq_1_8" and upgraded["voxel_offsets"] == ["mean"]
    assert upgraded["train"]["ema_decay"] is None and upgraded["anchor"]["extra_sizes"] == []
    assert upgraded["targets"]["iou"] == "rotated"
    assert upgraded["rpn"] == load_config("demo")["rpn"]               # what it had is kept
    demo = load_config("demo")
    (tmp_path / "v2.json").write_text(json.dumps(older(demo, 2)))
    # 2 lacks only the average, which that code did not keep, and the extra anchor sizes, the
    # nearest-axis matching and the pasting it did not have
    nothing_pasted = {name: 0 for name in demo["augment"]["paste"]}
    assert load_config(str(tmp_path / "v2.json")) == {**demo, "train": {**demo["train"], "ema_decay": None},
                                                      "anchor": {**demo["anchor"], "extra_sizes": []},
                                                      "targets": {**demo["targets"], "iou": "rotated"},
                                                      "augment": {**demo["augment"], "paste": nothing_pasted}}
    (tmp_path / "future.json").write_text(json.dumps({**load_config("demo"), "version": 9}))
    with pytest.raises(ValueError, match="config version 9; this code reads versions 1 to 6"):
        load_config(str(tmp_path / "future.json"))
    lacking = load_config("demo")
    del lacking["anchor"]
    (tmp_path / "lacking.json").write_text(json.dumps(lacking))
    with pytest.raises(ValueError, match="lacks anchor"):
        load_config(str(tmp_path / "lacking.json"))


def test_the_moving_average_of_the_weights_is_checkpointed_and_swapped_in_for_validation(tmp_path):
    """train.ema_decay: after each step average = d * average + (1 - d) * weights (the first step
    copies them); the average is an optimizer variable, so the run's checkpoint restores it on resume;
    averaged_weights holds it in the model while validating and saving, then puts the trained weights back."""
    import keras
    from voxelnet_keras.backend import tf
    from voxelnet_keras.config import load_config
    from voxelnet_keras.trainer import averaged_weights, make_optimizer
    train_cfg = {**load_config("demo")["train"], "ema_decay": 0.5, "learning_rate": 1.0, "clipnorm": 1e9}
    model = keras.Sequential([keras.Input((1,)), keras.layers.Dense(1, use_bias=False, kernel_initializer="zeros")])
    optimizer = make_optimizer({**train_cfg, "optimizer": "sgd", "momentum": 0.0})
    optimizer.build(model.trainable_variables)
    w = model.trainable_variables[0]
    for _ in range(3):                                     # gradient -1: the weight climbs 1, 2, 3
        optimizer.apply([tf.fill(w.shape, -1.0)], model.trainable_variables)
    average = 0.5 * (0.5 * 1 + 0.5 * 2) + 0.5 * 3          # 1, then 1.5, then 2.25
    with averaged_weights(model, optimizer, ema=True):
        assert float(w.numpy()[0, 0]) == pytest.approx(average)
    assert float(w.numpy()[0, 0]) == pytest.approx(3.0)
    path = tf.train.Checkpoint(model=model, optimizer=optimizer).save(str(tmp_path / "ckpt"))
    fresh = keras.Sequential([keras.Input((1,)), keras.layers.Dense(1, use_bias=False)])
    resumed = make_optimizer({**train_cfg, "optimizer": "sgd", "momentum": 0.0})
    resumed.build(fresh.trainable_variables)
    tf.train.Checkpoint(model=fresh, optimizer=resumed).restore(path).assert_existing_objects_matched()
    with averaged_weights(fresh, resumed, ema=True):
        assert float(fresh.trainable_variables[0].numpy()[0, 0]) == pytest.approx(average)
    assert float(fresh.trainable_variables[0].numpy()[0, 0]) == pytest.approx(3.0)
    with averaged_weights(fresh, resumed, ema=False):        # the paper: no average
        assert float(fresh.trainable_variables[0].numpy()[0, 0]) == pytest.approx(3.0)


def test_short_run_loss_falls_and_writes_outputs(small_run):
    rows = history(small_run)
    assert [int(r["epoch"]) for r in rows] == list(range(1, 9))
    first, last = float(rows[0]["loss"]), float(rows[-1]["loss"])
    assert last < 0.6 * first, (first, last)
    # Validation sees what inference sees (each frame's BatchNorm statistics): the positives'
    # score rises from the prior's 0.01 towards 1 and the best val loss is below the first.
    assert float(rows[-1]["val_pos_score"]) > float(rows[0]["val_pos_score"]) + 0.2
    assert min(float(r["val_loss"]) for r in rows[1:]) < float(rows[0]["val_loss"])
    for key in ("pos_score", "neg_above", "val_neg_above", "val_boxes_per_frame"):
        assert np.isfinite(float(rows[-1][key])), key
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


def test_batchnorm_freezes_after_its_epoch_stretched_to_the_run():
    from voxelnet_keras.train import batchnorm_frozen
    train = {"epochs": 45, "batchnorm_frozen_after_epoch": 39}
    assert [batchnorm_frozen(train, e, 45) for e in range(1, 46)] == [False] * 39 + [True] * 6
    assert [batchnorm_frozen(train, e, 90) for e in range(1, 91)] == [False] * 78 + [True] * 12
    paper = {"epochs": 35, "batchnorm_frozen_after_epoch": None}
    assert not any(batchnorm_frozen(paper, e, 35) for e in range(1, 36))


def test_frozen_batchnorm_needs_the_moving_averages_at_inference(tmp_path, sample_root, capsys):
    """Loading refuses such a config, so training and prediction do (a run's config.json edited by hand)."""
    from voxelnet_keras.config import load_config
    from voxelnet_keras.predict import main as predict
    config = load_config("small")
    config["train"]["batchnorm_frozen_after_epoch"] = 3
    (tmp_path / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="train.batchnorm_frozen_after_epoch' is 3, which needs inference.batchnorm "
                                         "'moving'"):
        load_config(tmp_path / "config.json")
    (tmp_path / "voxelnet.weights.h5").write_bytes(b"")
    with pytest.raises(SystemExit) as exit_:
        predict(["--weights", str(tmp_path / "voxelnet.weights.h5"), "--data-root", str(sample_root),
                 "--split", "sample", "--out", str(tmp_path / "out")])
    assert exit_.value.code == 2 and "inference.batchnorm 'moving'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    config["inference"]["batchnorm"] = "moving"
    (tmp_path / "config.json").write_text(json.dumps(config))
    assert load_config(tmp_path / "config.json")["train"]["batchnorm_frozen_after_epoch"] == 3


@pytest.mark.slow
def test_frozen_batchnorm_epochs_train_the_weights_and_keep_the_averages(sample_root, tmp_path):
    """Epoch 2 normalises by the averages epoch 1 left: they stay to the bit, the weights move."""
    import tensorflow as tf
    config = tmp_path / "frozen.json"
    config.write_text(json.dumps({"base": "small", "name": "frozen", "inference": {"batchnorm": "moving"},
                                  "train": {"epochs": 2, "batchnorm_frozen_after_epoch": 1}}))
    out = tmp_path / "run"
    proc = run("voxelnet_keras.train", "--config", str(config), "--data-root", str(sample_root), "--split", "sample",
               "--out", str(out), "--batch-size", "2", "--no-augment")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.count("BatchNorm frozen") == 1 and "Epoch 2/2 (lr 0.01, 1 replica(s) x micro-batch 1 x 2 " \
        "accumulated, BatchNorm frozen)" in proc.stdout
    after_1, after_2 = (tf.train.load_checkpoint(p) for p in
                        tf.train.get_checkpoint_state(str(out / "checkpoints")).all_model_checkpoint_paths)
    names = [n for n, _ in tf.train.list_variables(str(out / "checkpoints" / "ckpt-3"))]
    averages = [n for n in names if n.startswith("statistics/")]
    weights = [n for n in names if n.startswith("optimizer/_trainable_variables/")]
    assert len(averages) == 30 and len(weights) > 30
    assert all(np.array_equal(after_1.get_tensor(n), after_2.get_tensor(n)) for n in averages)
    assert all(not np.array_equal(after_1.get_tensor(n), after_2.get_tensor(n)) for n in weights)


def test_bench_times_trained_weights_with_the_config_beside_them(small_run, sample_root, tmp_path):
    """The bench's figures hold together: each stage timed, the floor the GFLOP over the measured
    peak, and the run's own config.json taken with --weights, here the run's folder (as predict takes it)."""
    out = tmp_path / "bench.json"
    proc = run("voxelnet_keras.bench", "--weights", str(small_run), "--data-root",
               str(sample_root), "--split", "sample", "--repeats", "1", "--no-train-step", "--precision", "fp32",
               "--json", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(out.read_text())
    assert result["config"] == str(small_run / "config.json") and result["frames"] == 6
    assert all(result["ms"][s] > 0 for s in ("load", "fov", "voxelize", "vfe", "middle", "rpn", "network", "total"))
    assert result["gflop"]["network"] == pytest.approx(sum(result["gflop"][s] for s in ("vfe", "middle", "rpn")))
    assert result["floor_ms"] == pytest.approx(result["gflop"]["total"] / result["matmul_peak_tflops"])
    assert result["ratio_to_floor"] == pytest.approx(result["ms"]["total"] / result["floor_ms"])
    assert 0 < result["median_voxels"] <= result["median_points_in_view"]
    assert result["pipeline_frames_per_s"]["one_core"] > 0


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
    # The same --out again, the weights named by their run folder: the same file, so no frame is redone
    # (the files stay as they were); another threshold redoes all.
    written = {f.name: f.stat().st_mtime_ns for f in files}
    (out / "000003.txt").unlink()                      # as if a run had died before writing it ...
    (out / "done.log").write_text("".join(f"{i:06d}\n" for i in range(6) if i != 3))
    again = run("voxelnet_keras.predict", "--weights", str(small_run), "--config", "small",
                "--data-root", str(sample_root), "--split", "sample", "--out", str(out), "--score-threshold", "0.05")
    assert again.returncode == 0 and "5 of 6 frames already complete" in again.stdout
    assert {f.name: f.stat().st_mtime_ns for f in sorted(out.glob("*.txt")) if f.stem != "000003"} == \
        {k: v for k, v in written.items() if k != "000003.txt"} and (out / "000003.txt").is_file()
    other = run("voxelnet_keras.predict", "--weights", str(small_run / "voxelnet.weights.h5"), "--config", "small",
                "--data-root", str(sample_root), "--split", "sample", "--out", str(out), "--score-threshold", "0.5")
    assert other.returncode == 0 and "other settings" in other.stderr and "already complete" not in other.stdout
    assert all(f.stat().st_mtime_ns > written[f.name] for f in out.glob("0*.txt") if f.name in written)


def test_empty_cloud_gives_zero_detections(small_run):
    from voxelnet_keras.config import load_config
    from kitti.frame import Frame
    from voxelnet_keras.predict import Detector
    detector = Detector(load_config("small"), small_run / "voxelnet.weights.h5")
    calib = kitti.Calibration(np.eye(3, 4), np.eye(3), np.eye(3, 4))
    for points in (np.zeros((0, 4), np.float32), np.array([[-30.0, 0, 0, 0.5]], np.float32)):
        detections = detector.detect(Frame("000000", points, calib, (375, 1242)))
        assert len(detections) == 0 and detections.lidar.shape == (0, 7) and detections.objects() == []


def test_weights_of_another_config_or_an_unreadable_file_are_named(small_run, tmp_path):
    from voxelnet_keras.config import load_config
    from voxelnet_keras.predict import Detector
    weights = small_run / "voxelnet.weights.h5"
    with pytest.raises(ValueError, match=r"voxelnet.weights.h5 do not fit config 'demo' \(Layer '.*\): pass the config "
                                         r"they were trained with \(--config; training writes it as config.json"):
        Detector(load_config("demo"), weights)                   # other widths: never a model left part fresh
    truncated = tmp_path / "cut.weights.h5"
    truncated.write_bytes(weights.read_bytes()[:4096])          # a copy that died half-way
    with pytest.raises(ValueError, match=r"cut.weights.h5: cannot read the file \(.*truncated"):
        Detector(load_config("small"), truncated)


@pytest.mark.slow
def test_nan_loss_stops_and_keeps_last_good_checkpoint(sample_root, tmp_path):
    # From epoch 2 the learning rate is absurd: the float32 weights overflow and the loss turns
    # non-finite (BatchNorm renormalises merely huge weights, so the rate must reach float32's range).
    config = tmp_path / "explode.json"
    config.write_text(json.dumps({"base": "small", "name": "explode",
                                  "train": {"epochs": 3, "lr_drop_epoch": 1,
                                            "learning_rate_after_drop": 1e38}}))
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


@pytest.mark.long
def test_kill_9_mid_epoch_resumes_from_the_step_checkpoint_with_the_same_weights(sample_root, tmp_path):
    """Step checkpoints every 2 optimizer steps; killed inside epoch 2 of 2, after epoch 1's row was
    written, the rerun resumes at the last step checkpoint, holds each epoch's row once and ends
    with the weights of an uninterrupted run (fp32, same seed); lengthened to 3 epochs, it resumes
    after epoch 2 (an epoch boundary) and adds one row."""
    import signal
    import time
    import h5py

    def args(out):
        return ["voxelnet_keras.train", "--config", "small", "--data-root", str(sample_root), "--split", "sample",
                "--out", str(out), "--epochs", "2", "--batch-size", "1", "--no-augment", "--checkpoint-every", "2"]

    straight = run(*args(tmp_path / "straight"))
    assert straight.returncode == 0, straight.stderr[-2000:]
    proc = subprocess.Popen([sys.executable, "-m", *args(tmp_path / "killed")], cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    index = tmp_path / "killed" / "checkpoints" / "checkpoint"
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None and not (index.is_file() and "ckpt-8" in index.read_text()):
        time.sleep(0.01)                                   # step 8 of 12: the second of epoch 2's 6 steps
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert [int(r["epoch"]) for r in history(tmp_path / "killed")] == [1], "not killed inside epoch 2"
    resumed = run(*args(tmp_path / "killed"))
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "resuming" in resumed.stdout and "of epoch 2" in resumed.stdout, resumed.stdout[:500]
    rows = history(tmp_path / "killed")
    assert [int(r["epoch"]) for r in rows] == [1, 2] and int(rows[-1]["steps"]) == 12
    for a, b in zip(history(tmp_path / "straight"), rows):
        assert float(a["loss"]) == pytest.approx(float(b["loss"]), rel=1e-5)

    def weights(path):
        with h5py.File(path, "r") as f:
            out = []
            f.visititems(lambda name, obj: out.append((name, obj[()])) if isinstance(obj, h5py.Dataset) else None)
            return out

    for (name, a), (_, b) in zip(weights(tmp_path / "straight" / "voxelnet.weights.h5"),
                                 weights(tmp_path / "killed" / "voxelnet.weights.h5")):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6, err_msg=name)
    longer = run(*args(tmp_path / "killed"), "--epochs", "3")      # a finished run, lengthened: epoch boundary
    assert longer.returncode == 0, longer.stderr[-2000:]
    resuming = [line for line in longer.stdout.splitlines() if line.startswith("resuming")]
    assert len(resuming) == 1 and resuming[0].endswith("after epoch 2"), longer.stdout[:500]
    assert [int(r["epoch"]) for r in history(tmp_path / "killed")] == [1, 2, 3]


def test_predict_on_a_root_without_imagesets_takes_the_standard_test_split(small_run, unzipped_root, tmp_path):
    """KITTI's zips carry no ImageSets/: the shipped standard split is used, said in one line, and
    `test` reads testing/ (training/ would refuse KITTI's test ids); --shard 0/7518 of the six test frames the
    root holds predicts its first frame alone. (train and val: kitti.Dataset's own test.)"""
    proc = run("voxelnet_keras.predict", "--weights", str(small_run / "voxelnet.weights.h5"), "--config", "small",
               "--data-root", str(unzipped_root), "--split", "test", "--shard", "0/7518", "--out", str(tmp_path / "r"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert [p.name for p in (tmp_path / "r").glob("*.txt")] == ["000000.txt"]
    notes = [line for line in proc.stderr.splitlines() if "has no ImageSets/" in line]
    assert len(notes) == 1 and "split 'test' is the standard one" in notes[0]


@pytest.mark.long
def test_predict_shards_fill_one_folder_as_one_process_does(small_run, sample_root, tmp_path):
    """--shard I/N over 2 processes writes the same result files as a single process."""
    common = ["voxelnet_keras.predict", "--weights", str(small_run / "voxelnet.weights.h5"), "--data-root",
              str(sample_root), "--split", "sample", "--score-threshold", "0.2"]
    assert run(*common, "--out", str(tmp_path / "one")).returncode == 0
    procs = [subprocess.Popen([sys.executable, "-m", *common, "--out", str(tmp_path / "sharded"), "--shard", f"{i}/2"],
                              cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for i in range(2)]
    assert all(p.wait(timeout=600) == 0 for p in procs)
    def results(folder):                     # TensorFlow on two cores is not bitwise reproducible
        return {p.name: [(o.type, o.box3d, o.score) for o in kitti.read_labels(p, need_score=True)]
                for p in (tmp_path / folder).glob("*.txt")}
    one, sharded = results("one"), results("sharded")
    assert len(one) == 6 and sorted(sharded) == sorted(one)
    for name in one:
        assert len(sharded[name]) == len(one[name]), name
        for (t1, b1, s1), (t2, b2, s2) in zip(one[name], sharded[name]):
            assert t1 == t2 and np.allclose(b1, b2, atol=0.011) and s1 == pytest.approx(s2, abs=1e-4)
    bad = run("voxelnet_keras.predict", "--weights", "w", "--data-root", ".", "--split", "s", "--out", "o",
              "--shard", "3/3")
    assert bad.returncode == 2 and "I must be in 0..N-1" in bad.stderr


def test_the_val_subset_is_fixed_evenly_spaced_and_the_whole_split_when_asked():
    from voxelnet_keras.train import val_subset_ids
    ids = [f"{i:06d}" for i in range(3769)]
    subset = val_subset_ids(ids, 200)
    assert len(subset) == 200 and subset[0] == ids[0] and subset[-1] == ids[-1]
    assert subset == val_subset_ids(ids, 200)                           # the same frames every epoch
    gaps = np.diff([int(i) for i in subset])
    assert gaps.min() >= 18 and gaps.max() <= 20                          # spread through the split
    assert val_subset_ids(ids, 0) == ids and val_subset_ids(ids[:5], 200) == ids[:5]
