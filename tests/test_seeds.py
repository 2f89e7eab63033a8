"""tools.seeds: the threshold comes from val, the figures from test, the spread over seeds as sample sd."""
import dataclasses

import numpy as np
import pytest


def test_the_summary_is_the_mean_and_sample_sd_of_the_seeds():
    from tools.seeds import summary
    rows = [{"threshold": t, "moderate": m, "auroc": None, "per_class": {"Car": c}}
            for t, m, c in ((0.4, 53.5, 20.0), (0.5, 46.6, 30.0), (0.6, 42.3, 40.0))]
    stats = summary(rows)
    assert stats["moderate"]["mean"] == pytest.approx(47.4667, abs=1e-4)
    assert stats["moderate"]["sd"] == pytest.approx(np.sqrt((6.0333 ** 2 + 0.8667 ** 2 + 5.1667 ** 2) / 2), abs=1e-3)
    assert stats["moderate"]["min"] == 42.3 and stats["AP Car"]["mean"] == 30.0 and stats["AP Car"]["sd"] == 10.0
    assert "auroc" not in stats                      # a column some seed could not compute is left out


def test_the_threshold_is_chosen_on_val_and_test_is_scored_at_it(sample_root):
    """Every labelled object of the five classes detected exactly, scored 0.8-0.9, and one box 40 m
    away at 0.2 in each frame: the threshold that keeps val's AP (bisected; here checked against
    every grid step) keeps the moderate objects and drops the strays, so test's moderate AP is 100
    with no stray among its boxes, and every match outscores every stray."""
    from kitti.eval import PAPER
    from kitti.io import KITTI_TYPES, read_labels
    from tools.seeds import above, moderate_ap, seed_figures
    ids = (sample_root / "ImageSets" / "sample.txt").read_text().split()
    # 14 copies of the six frames (6 moderate objects each, 3 of them cars): 42 moderate cars, over the
    # devkit's 41 recall samples (fewer cap R11's AP)
    gts = [read_labels(sample_root / "training" / "label_2" / f"{i}.txt", types=KITTI_TYPES) for i in ids] * 14
    dets = [[dataclasses.replace(g, score=0.9 - 0.01 * k - 1e-4 * n) for k, g in enumerate(frame) if g.type in PAPER]
            + [dataclasses.replace(frame[0], x=frame[0].x + 40.0, score=0.2)] for n, frame in enumerate(gts)]
    figures = seed_figures((gts, dets), (gts, dets))
    grid = np.round(np.arange(0.05, 1.0, 0.01), 6)
    full = moderate_ap(gts, dets)
    assert figures["threshold"] == max(t for t in grid if moderate_ap(gts, above(dets, t)) >= full - 1e-9)
    assert 0.2 < figures["threshold"] <= 0.9
    assert figures["moderate"] == pytest.approx(100.0) and figures["val_moderate"] == pytest.approx(100.0)
    assert figures["auroc"] == 1.0
    objects = sum(g.type in PAPER for frame in gts for g in frame)
    assert 0 < figures["boxes_per_frame"] <= objects / len(gts)
    assert figures["per_class"]["Car"] == pytest.approx(100.0) and figures["per_class_r40"]["Car"] == pytest.approx(100.0)
    assert figures["moderate_r40"] == figures["moderate_3d"] == figures["moderate_3d_r40"] == pytest.approx(100.0)
    assert figures["interval"] == figures["interval_r40"] == pytest.approx([100.0, 100.0])
    cars = sum(g.type == "Car" for frame in gts for g in frame)
    assert figures["test_objects"]["Car"]["all"] == cars >= figures["test_objects"]["Car"]["moderate"] >= 42


def test_the_bootstrap_interval_brackets_the_figure_and_widens_with_disagreeing_frames(sample_root):
    """Half of the frames' objects found exactly, the other half's boxes 40 m off: the moderate AP lies
    inside its 90% interval over resampled frames, which is tens of points wide; all found: no width."""
    from kitti.eval import PAPER
    from kitti.io import KITTI_TYPES, read_labels
    from tools.seeds import bootstrap_interval, moderate_ap
    ids = (sample_root / "ImageSets" / "sample.txt").read_text().split()
    gts = [read_labels(sample_root / "training" / "label_2" / f"{i}.txt", types=KITTI_TYPES) for i in ids] * 8
    dets = [[dataclasses.replace(g, x=g.x + 40.0 * (n % 2), score=0.9 - 0.01 * k) for k, g in enumerate(frame)
             if g.type in PAPER] for n, frame in enumerate(gts)]
    low, high = bootstrap_interval(gts, dets, 40)
    assert low < moderate_ap(gts, dets, 40) < high and high - low > 10
    exact = [[dataclasses.replace(d, x=g.x) for d, g in zip(frame, [g for g in gts[n] if g.type in PAPER])]
             for n, frame in enumerate(dets)]
    assert bootstrap_interval(gts, exact, 40) == pytest.approx([100.0, 100.0])


def test_a_split_without_labels_is_refused_before_any_training(sample_root, tmp_path, capsys):
    """The sample root's train split lists KITTI's 3,712 ids, of which six have files here: one line
    naming the split and the first frame without a label, exit status 2, nothing trained."""
    from tools.seeds import main
    with pytest.raises(SystemExit) as exit_:
        main(["--data-root", str(sample_root), "--out", str(tmp_path / "runs")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: split 'train' of ") and "without a label file" in err and "\n" not in err
    assert not (tmp_path / "runs").exists()
