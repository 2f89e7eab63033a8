"""The fused system fitted to the six sample frames names their moderate objects (the demo's
recipe end to end; its own file, so that the test workers train it beside the other fusion tests)."""
import json

import pytest

from conftest import fusion_cli, run_module, trains

# A ResNet-18 from scratch that fits the nine crops of the six frames. Seed 10 puts the 22-px car
# of 000001 (not moderate) in the 20% validation split; the default seed would hold out the
# moderate car of 000003, which a classifier "trained on those frames" should have seen.
FITTED_CLASSIFIER = ["--arch", "resnet18", "--no-pretrained", "--stage1-epochs", "40", "--stage1-lr", "3e-3",
                     "--stage2-epochs", "5", "--batch-size", "4", "--presize", "64", "--size", "48", "--lr-find-iters", "10",
                     "--seed", "10", "--workers", "0"]


@pytest.fixture(scope="module")
@trains
def fitted(sample_root, tmp_path_factory):
    """Both networks fitted to the six sample frames: the `demo_fit` VoxelNet (the demo's: small
    grid, Adam, each frame's BatchNorm statistics, for fitting few frames; 300 steps) and a
    ResNet-18 on the frames' crops. On a 2-core EPYC, 20 and 30 VoxelNet epochs
    found the five moderate objects inside the grid, 24 scored the car of 000003 at 0.9914, under
    the config's 0.992 (eq. 1.8's saturated scores). The classifier's naming varies with its
    length as much (30 + 4 epochs misnamed a car, 20 + 3 did not): 40 + 5, as long measured."""
    root = tmp_path_factory.mktemp("fitted")
    proc = run_module("voxelnet_keras.train", "--config", "demo_fit", "--data-root", str(sample_root), "--split", "sample",
                      "--out", str(root / "voxelnet"), "--epochs", "50", "--batch-size", "1", "--no-augment")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert run_module("resnet_fastai.crops", "--data-root", str(sample_root), "--split", "sample",
                      "--out", str(root / "crops")).returncode == 0
    proc = run_module("resnet_fastai.train", "--crops", str(root / "crops"), "--out", str(root / "classifier"),
                      *FITTED_CLASSIFIER)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return root


@pytest.mark.long
def test_fused_output_names_the_moderate_objects(fitted, sample_root, tmp_path):
    # The fused system's target: the class of at least 80% of the moderate ground truth. Five of the six
    # moderate objects lie inside the small grid's 51.2 m (the truck of 000001 is 69 m away),
    # so this asks for every one of those five, found at the paper's BEV IoU and named right.
    proc = fusion_cli("--split", "sample", "--data-root", sample_root, "--voxelnet-weights",
                      fitted / "voxelnet" / "voxelnet.weights.h5", "--classifier-weights",
                      fitted / "classifier" / "classifier.pth", "--out", tmp_path, "--eval")
    assert proc.returncode == 0, proc.stderr[-3000:]
    named = json.loads((tmp_path / "eval.json").read_text())["class_recall_moderate"]
    assert named["objects"] == 6
    assert named["named"] >= 0.8, named
    assert "found and named" in proc.stdout
