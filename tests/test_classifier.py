"""The classifier: crops, the recipe's transforms, the one-cycle schedule, metrics, a real run."""
import csv
import json
import subprocess
import sys

import numpy as np
import pytest

import kitti
from kitti.geometry import crop_box
from resnet_fastai.crops import balance, collect, make_crops
from resnet_fastai.metrics import classification_metrics
from conftest import native_bf16, trains

REPO = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_crops_of_sample_frames_match_labels(sample_root, tmp_path):
    rows, counts = make_crops(sample_root, "sample", tmp_path / "crops", per_class=1000, progress=False)
    assert counts["Car"] == 5 and counts["DontCare"] == 15 and counts["Misc"] == 1
    kept = {c: sum(r["class"] == c for r in rows) for c in ("Car", "Van", "Truck", "Pedestrian", "Cyclist")}
    assert kept == {"Car": 5, "Van": 0, "Truck": 1, "Pedestrian": 2, "Cyclist": 1}
    import cv2
    for r in rows:
        crop = cv2.imread(str(tmp_path / "crops" / r["path"]))
        w, h = float(r["x2"]) - float(r["x1"]), float(r["y2"]) - float(r["y1"])
        assert abs(crop.shape[1] - w) <= 2 and abs(crop.shape[0] - h) <= 2
    with open(tmp_path / "crops" / "manifest.csv") as f:
        manifest = list(csv.DictReader(f))
    assert len(manifest) == 9 and set(manifest[0]) == {"path", "frame", "index", "class", "x1", "y1", "x2", "y2",
                                                       "truncation", "occlusion"}
    assert (tmp_path / "crops" / "class_counts.png").is_file() and (tmp_path / "crops" / "examples.png").is_file()


def test_crop_pixels_are_the_box():
    image = np.arange(100 * 200 * 3, dtype=np.uint32).reshape(100, 200, 3).astype(np.uint8)
    assert crop_box(image, (10.2, 20.7, 30.0, 41.5)).shape == (22, 20, 3)
    assert crop_box(image, (190, 90, 250, 140)).shape == (10, 10, 3)       # clipped to the image
    assert crop_box(image, (300, 10, 320, 20)) is None


@pytest.mark.slow
def test_balancing_is_seeded(synth_root):
    found, _ = collect(kitti.Dataset(synth_root), kitti.Dataset(synth_root).ids("all"), progress=False)
    a, b, c = balance(found, 3, 0), balance(found, 3, 0), balance(found, 3, 1)
    assert [(f, i) for f, i, _ in a] == [(f, i) for f, i, _ in b] != [(f, i) for f, i, _ in c]
    available = {t: sum(o.type == t for *_, o in found) for t in ("Car", "Van", "Truck", "Pedestrian", "Cyclist")}
    kept = {t: sum(o.type == t for *_, o in a) for t in available}
    assert kept == {t: min(3, n) for t, n in available.items()} and sum(available.values()) > 15   # at most 3 a class


def test_metrics_against_hand_computation():
    cm = np.array([[8, 2, 0], [1, 6, 3], [0, 0, 10]])
    m = classification_metrics(cm, ["a", "b", "c"])
    assert m["accuracy"] == pytest.approx(24 / 30)
    precision = [8 / 9, 6 / 8, 10 / 13]
    recall = [8 / 10, 6 / 10, 10 / 10]
    f1 = [2 * p * r / (p + r) for p, r in zip(precision, recall)]
    assert m["precision"] == pytest.approx(np.mean(precision))
    assert m["recall"] == pytest.approx(np.mean(recall))
    assert m["f1"] == pytest.approx(np.mean(f1))
    assert m["per_class_accuracy"] == pytest.approx({"a": 0.8, "b": 0.6, "c": 1.0})


@pytest.mark.slow
def test_dataloaders_carry_exactly_the_presizing_transforms(digits_folder):
    from fastai.vision.all import AffineCoordTfm, Normalize, Resize, imagenet_stats
    from resnet_fastai.recipe import dataloaders
    dls = dataloaders(digits_folder, bs=8, num_workers=0)
    resize = [t for t in dls.train.after_item.fs if isinstance(t, Resize)]
    assert len(resize) == 1 and resize[0].size == (460, 460)
    affine = [t for t in dls.train.after_batch.fs if isinstance(t, AffineCoordTfm)]
    assert len(affine) == 1 and affine[0].size == 224
    norm = [t for t in dls.train.after_batch.fs if isinstance(t, Normalize)]
    assert len(norm) == 1 and np.allclose(norm[0].mean.flatten().cpu(), imagenet_stats[0])
    x, _ = dls.one_batch()
    assert tuple(x.shape) == (8, 3, 224, 224)
    assert len(dls.valid_ds) == 60 and len(dls.train_ds) == 240          # 20% validation


@pytest.fixture(scope="module")
@trains
def trained_run(digits_folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("resnet_run")
    cmd = [sys.executable, "-m", "resnet_fastai.train", "--crops", str(digits_folder), "--out", str(out),
           "--arch", "resnet18", "--no-pretrained", "--stage1-epochs", "4", "--stage1-lr", "3e-3",
           "--stage2-epochs", "1", "--stage2-lr", "1e-4:1e-3", "--batch-size", "32", "--presize", "48", "--size", "32",
           "--lr-find-iters", "20", "--workers", "0"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_short_run_learns_and_writes_every_output(trained_run):
    metrics = json.loads((trained_run / "metrics.json").read_text())
    for stage in ("stage1", "stage2"):
        for key in ("train_loss", "valid_loss", "accuracy", "precision", "recall", "f1", "per_class_accuracy",
                    "lr_find", "inference_ms_per_image", "classes"):
            assert key in metrics[stage]
    assert metrics["stage2"]["accuracy"] > 0.6                                    # chance is 0.2
    with open(trained_run / "history_stage1.csv") as f:
        history = list(csv.DictReader(f))
    assert [int(r["epoch"]) for r in history] == [1, 2, 3, 4]
    assert float(history[-1]["train_loss"]) < float(history[0]["train_loss"])
    for name in ("classifier.pth", "classifier.json", "lr_find_stage1.png", "lr_find_stage2.png", "loss_stage1.png",
                 "loss_stage2.png", "schedule_stage1.png", "schedule_stage2.png", "confusion_matrix.png"):
        assert (trained_run / name).is_file(), name


def test_schedule_is_a_true_one_cycle(trained_run):
    with open(trained_run / "schedule_stage1.csv") as f:
        rows = list(csv.DictReader(f))
    lr = np.array([float(r["lr"]) for r in rows])
    mom = np.array([float(r["mom"]) for r in rows])
    peak = lr.argmax() / (len(lr) - 1)
    assert 0.2 <= peak <= 0.3 and lr.max() == pytest.approx(3e-3, rel=0.05)   # sampled per iteration
    assert lr[0] == pytest.approx(3e-3 / 25) and lr[-1] < lr.max() / 100     # fastai: div 25, div_final 1e5
    assert mom[0] == pytest.approx(0.95) and mom.min() == pytest.approx(0.85, abs=1e-3)
    assert mom[-1] == pytest.approx(0.95, abs=1e-3) and mom.argmin() == lr.argmax()


def test_loaded_classifier_predicts_like_the_learner(trained_run, digits_folder):
    import cv2
    import torch
    from fastai.vision.all import load_learner  # noqa: F401  (fastai import order)
    from resnet_fastai import Classifier
    clf = Classifier.load(trained_run)
    paths = sorted(digits_folder.rglob("*.png"))[::25]
    images = [cv2.imread(str(p))[:, :, ::-1] for p in paths]
    names, probs = clf.predict(images)
    assert probs.shape == (len(paths), 5) and np.allclose(probs.sum(1), 1, atol=1e-5)
    # The learner's own validation pipeline on the same files gives the same probabilities.
    from resnet_fastai.recipe import dataloaders
    from fastai.vision.all import create_vision_model
    from resnet_fastai.recipe import ARCHS
    dls = dataloaders(digits_folder, bs=8, presize=48, size=32, num_workers=0)
    model = create_vision_model(ARCHS["resnet18"], 5, pretrained=False)
    model.load_state_dict(torch.load(trained_run / "classifier.pth", weights_only=True))
    model.eval()
    with torch.inference_mode():
        x, = dls.test_dl(paths).one_batch()[:1] if False else (dls.test_dl(paths, bs=len(paths)).one_batch()[0],)
        ref = torch.softmax(model(x), -1).numpy()
    np.testing.assert_allclose(probs, ref, atol=1e-4)
    assert names == [clf.classes[i] for i in ref.argmax(1)]


@pytest.mark.parametrize("precision,tolerance", [("fp32", 1e-5), ("bf16", 2e-2)])
def test_frozen_cpu_graph_equals_the_eager_network(trained_run, precision, tolerance):
    """The CPU path (frozen oneDNN graph, batches padded to 16) against the eager module, on 20
    crops (a full batch and a padded one); bf16 where the CPU computes it (emulated on a Skylake
    Xeon, 2 of 100 probabilities differed by 0.021)."""
    if precision == "bf16":
        native_bf16()
    from resnet_fastai import Classifier
    images = [np.random.default_rng(i).integers(0, 255, (30 + i, 20 + 2 * i, 3), np.uint8) for i in range(20)]
    frozen = Classifier.load(trained_run, device="cpu", precision=precision).probabilities(images)
    eager = Classifier.load(trained_run, device="cpu", precision=precision, frozen=False).probabilities(images)
    assert frozen.shape == eager.shape == (20, 5)
    np.testing.assert_allclose(frozen, eager, atol=tolerance)


def test_missing_weights_are_a_clear_error(tmp_path):
    from resnet_fastai import Classifier
    with pytest.raises(FileNotFoundError, match="resnet_fastai.train"):
        Classifier.load(tmp_path)


def test_a_foreign_or_corrupt_classifier_run_is_named(tmp_path):
    import torch
    from fastai.vision.all import create_vision_model
    from resnet_fastai import Classifier
    from resnet_fastai.recipe import ARCHS
    meta = {"arch": "resnet18", "classes": ["Car", "Van", "Truck", "Pedestrian", "Cyclist"], "presize": 64, "size": 48}
    torch.save(create_vision_model(ARCHS["resnet18"], 5, pretrained=False).state_dict(), tmp_path / "classifier.pth")
    meta_path = tmp_path / "classifier.json"
    meta_path.write_text('{"arch": "resnet18",\n "classes": [Car]}')
    with pytest.raises(ValueError, match=r"classifier.json, line 2: not JSON"):
        Classifier.load(tmp_path)
    meta_path.write_text(json.dumps({"arch": "resnet1O1", "classes": meta["classes"], "size": 0}))
    with pytest.raises(ValueError, match=r"classifier.json: arch 'resnet1O1' is not one of resnet18.*; "
                                         r"presize None is not .*; size 0 is not a positive"):
        Classifier.load(tmp_path)
    meta_path.write_text(json.dumps({**meta, "classes": meta["classes"] + ["Tram"]}))
    with pytest.raises(ValueError, match=r"classifier.pth: does not fit the resnet18 with 6 classes that classifier.json "
                                         r"names \(size mismatch"):
        Classifier.load(tmp_path)
    meta_path.write_text(json.dumps(meta))
    assert Classifier.load(tmp_path, device="cpu").classes == meta["classes"]
    (tmp_path / "classifier.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=r"classifier.pth: not a state dict that resnet_fastai.train wrote"):
        Classifier.load(tmp_path)
    meta_path.unlink()
    with pytest.raises(FileNotFoundError, match=r"classifier.json not found"):
        Classifier.load(tmp_path)


@pytest.mark.slow
def test_crops_too_few_to_split_or_of_one_class_are_named_before_a_run_folder(digits_folder, tmp_path):
    """fastai's own split of the crops (a fifth held out) decides: one class, or fewer training
    images than one batch (the last one, not full, is dropped: no step at all), is one line, exit 2."""
    import shutil
    from conftest import stderr_lines
    crops = tmp_path / "crops"
    for label, n in (("digit0", 4), ("digit1", 3)):
        (crops / label).mkdir(parents=True)
        for f in sorted((digits_folder / label).glob("*.png"))[:n]:
            shutil.copy(f, crops / label / f.name)
    shutil.copytree(crops / "digit0", tmp_path / "one" / "digit0")
    for folder, batch, needle in ((crops, 8, "6 images to train (1 of 7 held out to validate) fill no batch of --batch-size 8"),
                                  (tmp_path / "one", 2, "images of 1 class (digit0); a classifier needs two")):
        out = tmp_path / "run"
        proc = subprocess.run([sys.executable, "-m", "resnet_fastai.train", "--crops", str(folder), "--out", str(out),
                               "--arch", "resnet18", "--no-pretrained", "--workers", "0", "--batch-size", str(batch)],
                              cwd=REPO, capture_output=True, text=True, timeout=300)
        lines = stderr_lines(proc)
        assert proc.returncode == 2 and len(lines) == 1 and needle in lines[0], proc.stderr[-2000:]
        assert not out.exists()


def test_resnet_fastai_never_imports_tensorflow():
    code = "import resnet_fastai, resnet_fastai.train, resnet_fastai.crops, sys; assert 'tensorflow' not in sys.modules"
    assert subprocess.run([sys.executable, "-c", code], cwd=REPO).returncode == 0


@pytest.mark.long
def test_kill_9_then_resume_continues_the_one_cycle(digits_folder, tmp_path):
    import signal
    import time
    out = tmp_path / "run"
    args = [sys.executable, "-m", "resnet_fastai.train", "--crops", str(digits_folder), "--out", str(out),
            "--arch", "resnet18", "--no-pretrained", "--stage1-epochs", "4", "--stage1-lr", "3e-3",
            "--stage2-epochs", "1", "--stage2-lr", "1e-4:1e-3", "--batch-size", "32", "--presize", "40", "--size", "32",
            "--lr-find-iters", "5", "--workers", "0"]
    proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    import torch
    while time.time() < deadline and proc.poll() is None:
        try:
            if torch.load(out / "checkpoint.pth", weights_only=True)["epochs_done"] >= 2:
                break
        except (FileNotFoundError, RuntimeError, EOFError):
            pass
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    resumed = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "resuming stage1" in resumed.stdout
    with open(out / "history_stage1.csv") as f:
        assert [int(r["epoch"]) for r in csv.DictReader(f)] == [1, 2, 3, 4]
    with open(out / "schedule_stage1.csv") as f:
        rows = list(csv.DictReader(f))
    lr = np.array([float(r["lr"]) for r in rows])
    # One unbroken cycle: 7 full batches per epoch, the peak once, at about a quarter.
    assert len(lr) == 4 * (240 // 32) and 0.2 <= lr.argmax() / (len(lr) - 1) <= 0.3 and np.all(np.diff(lr[lr.argmax():]) <= 0)


def test_other_settings_in_same_out_are_refused(trained_run, digits_folder):
    proc = subprocess.run([sys.executable, "-m", "resnet_fastai.train", "--crops", str(digits_folder), "--out",
                           str(trained_run), "--arch", "resnet34"], cwd=REPO, capture_output=True, text=True)
    assert proc.returncode != 0 and "--overwrite" in proc.stderr


def test_device_is_cuda_only_where_torch_sees_a_gpu(trained_run):
    import torch
    from resnet_fastai import Classifier
    from resnet_fastai.inference import pick_device
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert pick_device("auto") == expected and pick_device("cpu") == "cpu"
    clf = Classifier.load(trained_run)                      # automatic choice
    assert next(clf.model.parameters()).device.type == expected
    assert Classifier.load(trained_run, device="cpu").predict([np.zeros((40, 30, 3), np.uint8)])[1].shape == (1, 5)
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="torch sees no CUDA GPU"):
            pick_device("cuda")


def test_projected_crops_are_the_3d_labels_projected_and_a_short_class_warns(sample_root, tmp_path, capsys):
    """--boxes projected cuts what fusion cuts (the 3D box projected, wider than the tight label
    box for pedestrians); a class with fewer objects than --per-class is named in a warning."""
    from kitti.geometry import projected_box2d
    data = kitti.Dataset(sample_root)
    rows, counts = make_crops(sample_root, "sample", tmp_path / "projected", per_class=3, progress=False,
                              boxes="projected")
    assert "warning: fewer than --per-class 3 crops of" in capsys.readouterr().err
    for row in rows:
        obj = data.labels(row["frame"])[int(row["index"])]
        expected = projected_box2d(obj, data.calib(row["frame"]), data.image_shape(row["frame"]))
        assert [float(row[k]) for k in ("x1", "y1", "x2", "y2")] == pytest.approx(expected)
    labelled, _ = make_crops(sample_root, "sample", tmp_path / "labels", per_class=3, progress=False)
    assert [r["path"] for r in rows] == [r["path"] for r in labelled]
    assert any(float(p["x2"]) - float(p["x1"]) > float(l["x2"]) - float(l["x1"]) for p, l in zip(rows, labelled))
