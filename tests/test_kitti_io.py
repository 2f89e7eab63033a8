"""Readers and writers against the six real KITTI frames, and every bad input."""
import numpy as np
import pytest

import kitti


def test_every_sample_file_reads(sample):
    ids = sample.ids("sample")
    assert ids == [f"{i:06d}" for i in range(6)]
    counts = {}
    for frame in ids:
        points = sample.velodyne(frame)
        assert points.dtype == np.float32 and points.shape[1] == 4 and len(points) > 100_000
        image = sample.image(frame)
        assert image.dtype == np.uint8 and image.shape[2] == 3
        assert image.shape[:2] == ((370, 1224) if frame == "000000" else (375, 1242))
        calib = sample.calib(frame)
        assert calib.P2.shape == (3, 4) and calib.R0.shape == (3, 3) and calib.V2C.shape == (3, 4)
        for obj in sample.labels(frame):
            counts[obj.type] = counts.get(obj.type, 0) + 1
            assert obj.score is None
    assert counts == {"Car": 5, "Truck": 1, "Cyclist": 1, "Pedestrian": 2, "Misc": 1, "DontCare": 15}


def test_image_is_rgb_not_bgr(sample):
    # The sky in the top rows of frame 000001 is blue-ish grey: blue must not be below red.
    sky = sample.image("000001")[:30].reshape(-1, 3).mean(0)
    assert sky[2] >= sky[0]


def test_first_label_fields(sample):
    obj = sample.labels("000000")[0]
    assert obj.type == "Pedestrian"
    assert obj.box2d == (712.40, 143.00, 810.73, 307.92)
    np.testing.assert_allclose(obj.box3d, [1.84, 1.47, 8.41, 1.89, 0.48, 1.20, 0.01])


def test_label_round_trip(sample, tmp_path):
    objects = sample.labels("000001")
    kitti.write_labels(tmp_path / "a.txt", objects)
    again = kitti.read_labels(tmp_path / "a.txt")
    assert [o.type for o in again] == [o.type for o in objects]
    for a, b in zip(objects, again):
        np.testing.assert_allclose(a.box3d, b.box3d, atol=0.006)
        np.testing.assert_allclose(a.box2d, b.box2d, atol=0.006)
    scored = [kitti.Object3D(**{**o.__dict__, "score": 0.5}) for o in objects]
    kitti.write_labels(tmp_path / "b.txt", scored)
    lines = (tmp_path / "b.txt").read_text().splitlines()
    assert all(len(line.split()) == 16 for line in lines)
    assert all(len(line.split()) == 15 for line in (tmp_path / "a.txt").read_text().splitlines())
    assert kitti.read_labels(tmp_path / "b.txt")[0].score == 0.5


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    from kitti.io import write_atomic, write_text_atomic
    target = tmp_path / "run" / "history.csv"
    write_text_atomic(target, "epoch\n1\n")

    def dies_half_way(tmp):
        tmp.write_text("epoch\n1\n2")
        raise KeyboardInterrupt                 # a run stopped mid-write
    with pytest.raises(KeyboardInterrupt):
        write_atomic(target, dies_half_way)
    assert target.read_text() == "epoch\n1\n"
    assert [p.name for p in target.parent.iterdir()] == ["history.csv"]


def test_png_written_atomically_reads_back_the_same_rgb_pixels(sample, tmp_path):
    from kitti.io import read_image, write_png_atomic
    image = sample.image("000001")[:40, :60]
    write_png_atomic(tmp_path / "crop.png", image)
    np.testing.assert_array_equal(read_image(tmp_path / "crop.png"), image)   # PNG is lossless, RGB stays RGB
    assert [p.name for p in tmp_path.iterdir()] == ["crop.png"]


def test_velodyne_size_not_multiple_of_16_or_empty(tmp_path):
    path = tmp_path / "000000.bin"
    path.write_bytes(b"\0" * 20)
    with pytest.raises(kitti.KittiFormatError, match="000000.bin.*multiple of 16"):
        kitti.read_velodyne(path)
    path.write_bytes(b"")                               # not a frame without returns: zero detections would hide it
    with pytest.raises(kitti.KittiFormatError, match="000000.bin: velodyne scan is empty"):
        kitti.read_velodyne(path)


@pytest.mark.parametrize("mistake", ["float64", "no reflectance", "intensity 0-255"])
def test_a_scan_that_is_not_kittis_is_named(sample_root, tmp_path, mistake):
    points = kitti.read_velodyne(sample_root / "training/velodyne/000000.bin")
    assert 0 <= points[:, 3].min() and points[:, 3].max() <= 1                    # a real scan passes
    wrong = {"float64": points.astype(np.float64),
             "no reflectance": points[: len(points) // 4 * 4, :3],              # 12 bytes a point, read as 16
             "intensity 0-255": points * [1, 1, 1, 255]}[mistake]
    path = tmp_path / "000000.bin"
    path.write_bytes(np.ascontiguousarray(wrong, dtype=wrong.dtype if mistake == "float64" else np.float32).tobytes())
    for points_read in (None, 4096):                                            # the reader and the frame check
        with pytest.raises(kitti.KittiFormatError, match=r"000000.bin: .*reflectance outside \[0, 1\]"):
            kitti.read_velodyne(path, max_points=points_read)


@pytest.mark.parametrize("drop", ["P2", "R0_rect", "Tr_velo_to_cam"])
def test_calibration_missing_matrix(sample_root, tmp_path, drop):
    text = (sample_root / "training/calib/000001.txt").read_text()
    path = tmp_path / "calib.txt"
    path.write_text("".join(l + "\n" for l in text.splitlines() if not l.startswith(drop + ":")))
    with pytest.raises(kitti.KittiFormatError, match=f"calib.txt.*missing {drop}"):
        kitti.Calibration.from_file(path)


def test_calibration_wrong_value_count(sample_root, tmp_path):
    lines = (sample_root / "training/calib/000001.txt").read_text().splitlines()
    lines[2] = " ".join(lines[2].split()[:-1])          # P2 with 11 values
    path = tmp_path / "calib.txt"
    path.write_text("\n".join(lines))
    with pytest.raises(kitti.KittiFormatError, match="line 3: P2 has 11 values, expected 12"):
        kitti.Calibration.from_file(path)


def test_label_too_few_or_too_many_fields_and_non_numeric(tmp_path):
    path = tmp_path / "l.txt"
    path.write_text("Car 0.00 0 1.55 614.24 181.78 727.31 284.77 1.57 1.73 4.15 1.00 1.75 13.22 1.62\n"
                    "Car 0 0 1.5 1 2 3\n")
    with pytest.raises(kitti.KittiFormatError, match="l.txt, line 2: 7 fields, expected 15"):
        kitti.read_labels(path)
    path.write_text("Car 0.00 0 1.55 614.24 181.78 727.31 284.77 1.57 1.73 4.15 1.00 1.75 13.22 1.62 0.9 7\n")
    with pytest.raises(kitti.KittiFormatError, match="l.txt, line 1: 17 fields, expected 15"):     # not a silent 16
        kitti.read_labels(path, need_score=True)
    path.write_text("Car 0.00 0 1.55 614.24 181.78 727.31 abc 1.57 1.73 4.15 1.00 1.75 13.22 1.62\n")
    with pytest.raises(kitti.KittiFormatError, match="line 1: non-numeric field 'abc'"):
        kitti.read_labels(path)


def test_a_ground_truth_type_kitti_does_not_have_is_named(tmp_path):
    line = "Carr 0.00 0 1.55 614.24 181.78 727.31 284.77 1.57 1.73 4.15 1.00 1.75 13.22 1.62\n"
    path = tmp_path / "l.txt"
    path.write_text("Van" + line[4:] + line)
    with pytest.raises(kitti.KittiFormatError, match=r"l.txt, line 2: unknown object type 'Carr' \(did you mean 'Car'\?\)"):
        kitti.read_labels(path, types=kitti.io.KITTI_TYPES)
    assert [o.type for o in kitti.read_labels(path)] == ["Van", "Carr"]       # a result file may name any class
    root = tmp_path / "kitti"                                                  # the dataset and the evaluation refuse it
    (root / "training" / "label_2").mkdir(parents=True)
    (root / "training" / "label_2" / "000000.txt").write_text(line)
    with pytest.raises(kitti.KittiFormatError, match="000000.txt, line 1: unknown object type 'Carr'"):
        kitti.Dataset(root).labels("000000")
    from kitti.eval import load_folders
    with pytest.raises(kitti.KittiFormatError, match="000000.txt, line 1: unknown object type 'Carr'"):
        load_folders(root / "training" / "label_2", tmp_path, None)


def test_result_needs_score(tmp_path):
    path = tmp_path / "r.txt"
    path.write_text("Car 0.00 0 1.55 614.24 181.78 727.31 284.77 1.57 1.73 4.15 1.00 1.75 13.22 1.62\n")
    with pytest.raises(kitti.KittiFormatError, match="no score column"):
        kitti.read_labels(path, need_score=True)


def test_unreadable_image(sample_root, tmp_path):
    path = tmp_path / "000000.png"
    path.write_bytes(b"not a png")
    with pytest.raises(kitti.KittiFormatError, match="000000.png.*cannot read image"):
        kitti.read_image(path)
    whole = (sample_root / "training" / "image_2" / "000003.png").read_bytes()
    path.write_bytes(whole[:len(whole) // 2])          # a copy that stopped half-way: never half an image
    with pytest.raises(kitti.KittiFormatError, match="000000.png: cannot read image .*cut short"):
        kitti.read_image(path)
    with pytest.raises(kitti.KittiFormatError):
        kitti.read_image(tmp_path / "absent.png")


@pytest.mark.parametrize("bad", ["../../etc/passwd", "12345", "0000001", "00000a", ""])
def test_frame_id_must_be_six_digits(sample, bad):
    with pytest.raises(ValueError, match="six digits"):
        sample.velodyne(bad)


def test_missing_frame_names_id_and_root(sample, sample_root):
    with pytest.raises(FileNotFoundError, match=f"999999.*{sample_root}"):
        sample.calib("999999")


def test_missing_root():
    with pytest.raises(FileNotFoundError, match="does not exist"):
        kitti.Dataset("/nonexistent/kitti")


def test_split_files(sample, sample_root):
    assert len(sample.ids("train")) == 3712 and len(sample.ids("val")) == 3769
    assert {"000000", "000003"} <= set(sample.ids("train"))
    assert sample.ids(sample_root / "ImageSets" / "sample.txt") == sample.ids("sample")


def test_a_split_of_no_frames_is_an_error(sample, tmp_path):
    empty = tmp_path / "none.txt"
    empty.write_text("\n\n")                          # a command on it would say "wrote 0 files" and stop
    with pytest.raises(kitti.KittiFormatError, match=r"none.txt: lists no frames \(expected one six-digit id"):
        sample.ids(empty)


def test_calibration_given_twice_or_from_kitti_raw(sample_root, tmp_path):
    lines = (sample_root / "training/calib/000001.txt").read_text().splitlines()
    path = tmp_path / "calib.txt"
    path.write_text("\n".join(lines + [lines[2]]))             # P2 again: which one would the boxes use?
    with pytest.raises(kitti.KittiFormatError, match=f"line {len(lines) + 1}: P2 given twice"):
        kitti.Calibration.from_file(path)
    path.write_text("calib_time: 15-Mar-2012 11:37:16\nR: " + " ".join(["0"] * 9) + "\nT: 0 0 0\n")
    with pytest.raises(kitti.KittiFormatError, match="missing P2, R0_rect, Tr_velo_to_cam .*KITTI raw's calib_velo_to_cam"):
        kitti.Calibration.from_file(path)


def test_calibration_singular_transform(sample_root, tmp_path):
    lines = (sample_root / "training/calib/000001.txt").read_text().splitlines()
    lines = [("Tr_velo_to_cam: " + " ".join(["0"] * 12)) if l.startswith("Tr_velo_to_cam") else l for l in lines]
    path = tmp_path / "calib.txt"
    path.write_text("\n".join(lines))
    with pytest.raises(kitti.KittiFormatError, match="not an invertible"):
        kitti.Calibration.from_file(path)


@pytest.mark.slow
def test_tests_skip_without_the_sample_frames_except_in_ci(tmp_path):
    """Someone who cloned the repository without ../shared/kitti_sample gets skips naming
    KITTI_SAMPLE; CI (CI=true) gets a failure, so the frames cannot silently go missing there."""
    import os
    import subprocess
    import sys
    from pathlib import Path
    repo = Path(__file__).resolve().parents[1]
    (tmp_path / "conftest.py").write_text((repo / "tests" / "conftest.py").read_text())
    (tmp_path / "test_needs_frames.py").write_text("def test_frames(sample_root):\n    assert sample_root\n")
    for ci, expected in (("false", "1 skipped"), ("true", "1 error")):
        env = dict(os.environ, KITTI_SAMPLE=str(tmp_path / "nowhere"), CI=ci)
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", "."],
                              cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
        assert expected in proc.stdout, proc.stdout[-1500:]
        if ci == "false":
            assert "KITTI_SAMPLE" in proc.stdout


def test_result_scores_keep_their_ranking_near_one(tmp_path):
    """Scores of a trained VoxelNet crowd near 1 (0.99991, 0.99996, ...): written with 4 decimals
    they tied at 1.0000 and the evaluation lost their order."""
    scores = [0.99991, 0.99996, 0.999999, 0.5]
    objects = [kitti.Object3D("Car", 0, 0, 0.1, (1, 2, 3, 4), 1.5, 1.6, 3.9, 1, 1.6, 20, 0.1, s) for s in scores]
    kitti.write_labels(tmp_path / "000000.txt", objects)
    back = [o.score for o in kitti.read_labels(tmp_path / "000000.txt", need_score=True)]
    assert back == pytest.approx(scores, abs=1e-12) and len(set(back)) == 4


def test_trainval_is_train_and_val_where_imagesets_has_no_such_file(sample):
    assert not (sample.root / "ImageSets" / "trainval.txt").exists()
    ids = sample.ids("trainval")
    assert ids == sorted(set(sample.ids("train")) | set(sample.ids("val"))) and len(ids) == 3712 + 3769


def test_the_shipped_splits_are_the_standard_ones(sample_root):
    from kitti.dataset import STANDARD_SPLITS
    read = lambda path: path.read_text().split()
    for name in ("train", "val", "test"):
        assert read(STANDARD_SPLITS / f"{name}.txt") == read(sample_root / "ImageSets" / f"{name}.txt")
    train, val, test = (read(STANDARD_SPLITS / f"{n}.txt") for n in ("train", "val", "test"))
    assert (len(train), len(val), len(test)) == (3712, 3769, 7518) and not set(train) & set(val)
    assert read(STANDARD_SPLITS / "trainval.txt") == sorted(train + val) == [f"{i:06d}" for i in range(7481)]


def test_a_root_without_imagesets_falls_back_to_the_standard_splits(unzipped_root, capsys):
    """The shipped split keeps the frames the root holds (the sample's 000000-000005: 000000 and 000003 are
    in train, 000001, 000002, 000004 and 000005 in val, all six in test's ids), and says so in one line."""
    data = kitti.Dataset(unzipped_root)
    assert data.ids("train") == ["000000", "000003"] and data.ids("val") == ["000001", "000002", "000004", "000005"]
    said = capsys.readouterr().err.strip().splitlines()
    assert len(said) == 2 and all("has no ImageSets/" in line for line in said)
    assert said[0].endswith("(3,712 frames, 2 of them in this root)") and "3,769 frames, 4 of" in said[1]
    test = kitti.Dataset.for_split(unzipped_root, "test")
    assert test.part.name == "testing" and test.ids("test") == [f"{i:06d}" for i in range(6)]
    assert test.path("velodyne", "000003", ".bin").parent == unzipped_root / "testing" / "velodyne"
    with pytest.raises(ValueError, match="unlabelled testing/ frames"):
        data.ids("test")                      # training/ with KITTI's test ids would read other frames

