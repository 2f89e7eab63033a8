"""Beyond one device, on this CPU: MirroredStrategy over two logical CPU devices and
MultiWorkerMirroredStrategy over two local worker processes give the weights of the one-device
step that accumulates the same frames; the epoch's frames are shared out without overlap; the
classifier trains under torch DDP (gloo) on two processes."""
import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO, run_module, trains
from voxelnet_keras.data import epoch_order


def test_epoch_order_shares_each_step_between_workers():
    shares = [epoch_order(11, 0, 3, True, step_frames=2, worker=w, workers=2, whole_steps=True) for w in range(2)]
    assert len(shares[0]) == len(shares[1]) == 4                       # 2 whole steps of 2 x 2 frames; 3 left out
    assert not set(shares[0]) & set(shares[1])
    full = epoch_order(11, 0, 3, True)
    assert list(full[:8].reshape(2, 2, 2)[:, 0].ravel()) == list(shares[0])
    resumed = epoch_order(11, 0, 3, True, step_frames=2, skip_steps=1, worker=1, workers=2, whole_steps=True)
    assert list(resumed) == list(shares[1][2:])
    assert len(epoch_order(5, 0, 1, False, step_frames=2)) == 5       # one replica: the short last step stays


@pytest.fixture(scope="module")
def two_frames(tmp_path_factory):
    path = tmp_path_factory.mktemp("split") / "two.txt"
    path.write_text("000000\n000001\n")
    return path


def train_args(sample_root, split, out, *extra):
    return ("voxelnet_keras.train", "--config", "small", "--data-root", str(sample_root), "--split", str(split),
            "--out", str(out), "--epochs", "1", "--batch-size", "2", "--no-augment", *extra)


@pytest.fixture(scope="module")
@trains
def one_device_run(sample_root, two_frames, tmp_path_factory):
    """The reference: one device accumulating the two frames into one SGD step."""
    out = tmp_path_factory.mktemp("one") / "run"
    proc = run_module(*train_args(sample_root, two_frames, out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


def trainable_weights(run):
    from voxelnet_keras.model import build_model
    model = build_model(json.loads((run / "config.json").read_text()))
    model.load_weights(run / "voxelnet.weights.h5")
    return [v.numpy() for v in model.trainable_weights]


def assert_same_step(run, reference):
    """fp32; the gradients' sums differ only in the order of float additions."""
    history = [(run / "history.csv").read_text().splitlines()[1], (reference / "history.csv").read_text().splitlines()[1]]
    assert history[0].split(",")[1] == history[1].split(",")[1] == "1"      # one optimizer step each
    for a, b in zip(trainable_weights(run), trainable_weights(reference)):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6 * np.abs(b).max())


def test_mirrored_over_two_cpu_devices_equals_one_device_accumulating(sample_root, two_frames, one_device_run, tmp_path):
    proc = run_module(*train_args(sample_root, two_frames, tmp_path / "run", "--strategy", "mirrored",
                                  "--cpu-replicas", "2"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "2 replica(s) x micro-batch 1 x 1 accumulated" in proc.stdout
    assert json.loads((tmp_path / "run" / "run.json").read_text())["replicas"] == 2
    assert_same_step(tmp_path / "run", one_device_run)


def free_ports(n):
    sockets = [socket.socket() for _ in range(n)]
    for s in sockets:
        s.bind(("localhost", 0))
    ports = [s.getsockname()[1] for s in sockets]
    for s in sockets:
        s.close()
    return ports


@pytest.mark.long
def test_multiworker_two_processes_agree_and_equal_one_device(sample_root, two_frames, one_device_run, tmp_path):
    cluster = {"worker": [f"localhost:{p}" for p in free_ports(2)]}
    procs = []
    for index in range(2):
        env = dict(os.environ, TF_CPP_MIN_LOG_LEVEL="2",
                   TF_CONFIG=json.dumps({"cluster": cluster, "task": {"type": "worker", "index": index}}))
        procs.append(subprocess.Popen([sys.executable, "-m", *train_args(sample_root, two_frames, tmp_path / "run",
                                                                          "--strategy", "multiworker")],
                                      cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    outputs = [p.communicate(timeout=600) for p in procs]
    for p, (_, err) in zip(procs, outputs):
        assert p.returncode == 0, err[-2000:]
    checksums = [next(line for line in out.splitlines() if line.startswith("weights checksum")) for out, _ in outputs]
    assert checksums[0] == checksums[1]                                  # both workers hold the same weights
    assert not any(p.name.startswith(".checkpoints-worker") for p in (tmp_path / "run").iterdir())
    assert_same_step(tmp_path / "run", one_device_run)                   # written by the chief only


@pytest.mark.slow
def test_classifier_ddp_on_two_processes(digits_folder, tmp_path):
    """torchrun, 2 processes, gloo (fastai's distrib_ctx): each trains on half of every epoch,
    DDP keeps their weights equal, rank 0 alone writes the run. Without GPUs BatchNorm keeps
    per-process statistics (SyncBatchNorm is GPU-only), so a step is not exactly the one-process
    step on the same batch; on GPUs SyncBatchNorm makes it so (not tested here)."""
    out = tmp_path / "run"
    bs = 16
    proc = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                           "-m", "resnet_fastai.train", "--crops", str(digits_folder), "--out", str(out), "--arch",
                           "resnet18", "--no-pretrained", "--stage1-epochs", "2", "--stage2-epochs", "1",
                           "--stage2-lr", "1e-4:1e-3", "--batch-size", str(bs), "--presize", "40", "--size", "32",
                           "--lr-find-iters", "5", "--workers", "0"],
                          cwd=REPO, capture_output=True, text=True, timeout=900,
                          env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    checksums = sorted(line.split(": ", 1)[1] for line in proc.stdout.splitlines() if "weights checksum" in line)
    assert len(checksums) == 2 and checksums[0] == checksums[1]
    assert proc.stdout.count("classifier: ") == 1                     # rank 0 reports, and writes, alone
    for name in ("metrics.json", "classifier.pth", "checkpoint.pth", "lr_find_stage1.png", "history_stage2.csv"):
        assert (out / name).is_file(), name
    schedule = (out / "schedule_stage1.csv").read_text().splitlines()[1:]
    assert len(schedule) == 2 * (240 // 2 // bs)                      # each process: half of every epoch
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["stage2"]["epochs"] == 1 and 0 <= metrics["stage2"]["accuracy"] <= 1
