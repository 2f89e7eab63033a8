"""`python fusion.py --demo`: synthetic KITTI and two small models, made on first use and cached.

The first run writes 130 synthetic frames (kitti.synth), trains the `demo_fit` VoxelNet (the small
grid, Adam) on their train split and a ResNet-18 (no download: random initialisation) on their
crops, all on the CPU; later runs find everything in .cache/demo and go straight to the fusion.
"""
import json
import shutil
import time
from pathlib import Path

from kitti.io import write_text_atomic
from resnet_fastai.inference import WEIGHTS_NAME as CLASSIFIER_FILE
from voxelnet_keras.runio import WEIGHTS_NAME as VOXELNET_FILE

REPO = Path(__file__).resolve().parent.parent
CACHE = REPO / ".cache" / "demo"
FRAMES = 130
DEMO_VERSION = 9             # raise it when the demo's models or recipe change: older caches are retrained
# 24 epochs of the 65 training frames without augmentation (1,560 Adam steps; 10 min 32 s alone on a
# 2-core AMX Xeon, 2026-12-16): the demo's first run should stay within 15 minutes on a 2-core CPU (30 epochs
# took 15 min 1 s and 16 min 12 s on two days: docs/dev/experiments.md), and the model fits the frames it shows (000123 is one
# of them: 6 boxes, its 5 moderate objects found); the demo config's own 45 augmented epochs are for larger
# synthetic sets (docs/dev/experiments.md). `demo_fit` is the demo config with each frame's BatchNorm statistics (fitting
# few frames, they served the demo frame better than frozen BatchNorm epochs: 1 of its 6 objects found
# instead of 3; docs/dev/experiments.md) and the narrower RPN the demo config had until 2026-12-16
# (the demo's first run must stay within 15 minutes).
VOXELNET_ARGS = ["--config", "demo_fit", "--split", "train", "--seed", "0", "--epochs", "24", "--no-augment"]
CLASSIFIER_ARGS = ["--arch", "resnet18", "--no-pretrained", "--stage1-epochs", "6", "--stage1-lr", "3e-3",
                   "--stage2-epochs", "2", "--stage2-lr", "1e-4:1e-3", "--presize", "96", "--size", "64",
                   "--batch-size", "32", "--lr-find-iters", "30", "--workers", "0"]   # TensorFlow is loaded: no fork


def prepare_demo(cache=CACHE):
    """Paths of the demo's data root and weights, making whatever is missing (and retraining the
    models of a cache made by another DEMO_VERSION)."""
    cache = Path(cache)
    stamp = cache / "ready.json"
    data, voxelnet, crops, classifier = cache / "kitti", cache / "voxelnet", cache / "crops", cache / "classifier"
    if stamp.is_file():
        ready = json.loads(stamp.read_text())
        if ready.get("version") == DEMO_VERSION:
            return {k: Path(ready[k]) for k in ("data_root", "voxelnet", "classifier")}
        print(f"demo: the cache in {cache} is from another version of the demo; retraining its models")
        stamp.unlink()
        shutil.rmtree(voxelnet, ignore_errors=True)
        shutil.rmtree(classifier, ignore_errors=True)
    start = time.perf_counter()
    if not (data / "ImageSets" / "all.txt").is_file():
        print(f"demo: writing {FRAMES} synthetic KITTI frames to {data}")
        from kitti import synth
        synth.generate(data, FRAMES, seed=0, progress=True, scenes="simple")
    if not (voxelnet / VOXELNET_FILE).is_file() or not (voxelnet / "done").is_file():
        print("demo: training the demo VoxelNet on the synthetic train split")
        from voxelnet_keras import train
        train.main(["--data-root", str(data), "--out", str(voxelnet), *VOXELNET_ARGS])
        (voxelnet / "done").touch()
    if not (classifier / CLASSIFIER_FILE).is_file():
        print("demo: cropping the synthetic train split and training a small classifier")
        from resnet_fastai import crops as crop_tool, train as clf_train
        shutil.rmtree(crops, ignore_errors=True)
        crop_tool.make_crops(data, "train", crops, per_class=200, seed=0)
        clf_train.main(["--crops", str(crops), "--out", str(classifier), *CLASSIFIER_ARGS])
    paths = {"data_root": str(data), "voxelnet": str(voxelnet / VOXELNET_FILE),
             "classifier": str(classifier / CLASSIFIER_FILE)}
    write_text_atomic(stamp, json.dumps({**paths, "version": DEMO_VERSION,
                                         "seconds": round(time.perf_counter() - start, 1)}, indent=2))
    return {k: Path(v) for k, v in paths.items()}
