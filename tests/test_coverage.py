"""tools.coverage: positives counted per box and anchor size, candidates' reach per class, by hand."""
import json

import numpy as np
import pytest

from kitti.io import Object3D
from tools import coverage
from voxelnet_keras.anchors import anchor_sizes, make_anchors
from voxelnet_keras.config import load_config
from voxelnet_keras.targets import POSITIVE, assign_targets


def label(type_, x, z, l, w, ry=0.0, score=None):
    return Object3D(type_, 0.0, 0, 0.0, (100, 100, 200, 180), 1.5, w, l, x, 1.6, z, ry, score)


def test_reach_is_each_objects_best_overlap_by_hand():
    # A 4 x 2 m car and a copy 1 m along its length: overlap 3 x 2 of a union 10 -> IoU 0.6.
    car = label("Car", 0.0, 20.0, 4.0, 2.0)
    # A 10 x 2.5 m truck at ry 0.5 and a copy 2 m along its own length (camera x, z: cos ry, -sin ry):
    # IoU 8 / 12. Read with the wrong turn (+ry in the ground plane) the copy slides sideways instead.
    ry = 0.5
    truck = label("Truck", 10.0, 30.0, 10.0, 2.5, ry)
    moved = label("Truck", 10.0 + 2 * np.cos(ry), 30.0 - 2 * np.sin(ry), 10.0, 2.5, ry, score=0.4)
    lonely = label("Car", -10.0, 40.0, 4.0, 2.0)
    gts = [[car, truck, lonely], [label("Pedestrian", 3.0, 8.0, 0.8, 0.6)]]
    dets = [[label("Car", 1.0, 20.0, 4.0, 2.0, score=0.9), moved], []]
    reach = coverage.candidate_reach(gts, dets, ("Car", "Truck", "Pedestrian", "Cyclist"))
    assert reach["Car"]["objects"] == 2
    assert reach["Car"]["reached_0.5"] == 0.5 and reach["Car"]["reached_0.7"] == 0.0
    assert reach["Car"]["best_iou_median"] == pytest.approx(0.3)           # (0.6 + 0) / 2
    assert reach["Truck"]["best_iou_median"] == pytest.approx(8 / 12)
    assert reach["Pedestrian"] == {"objects": 1, "reached_0.5": 0.0, "reached_0.7": 0.0, "best_iou_median": 0.0}
    assert reach["Cyclist"]["objects"] == 0 and reach["Cyclist"]["reached_0.5"] is None


def test_positives_sit_on_the_anchor_size_of_the_box():
    config = load_config("demo")
    anchors = make_anchors(config)
    sizes = [(l, w) for l, w, _, _ in anchor_sizes(config)]
    cells = anchors[20, [8, 30, 52], 0]                          # three cells far apart, yaw 0
    boxes = np.array([[x, y, z, l, w, 1.6, 0.0] for (x, y, z), (l, w) in zip(cells[:, :3], sizes)], np.float32)
    ignored = np.zeros(len(boxes), bool)
    labels, _ = assign_targets(anchors, boxes, ignored, config)
    count, by_size, best = coverage.positives_per_box(anchors, boxes, ignored, labels, config)
    assert best == pytest.approx(1.0)                              # each box is one of the anchors
    for g in range(len(boxes)):
        assert by_size[g].argmax() == g and by_size[g, g] >= 1     # car, van, truck: on its own size
    assert count.sum() == (labels == POSITIVE).sum()              # every positive counted once
    assert (by_size.sum(1) == count).all()


def test_the_command_on_synthetic_frames(synth_root, tmp_path, capsys):
    # Candidates that are val's labels themselves reach every object at IoU 0.7.
    run = tmp_path / "run"
    (run / "candidates_val").mkdir(parents=True)
    import kitti
    data = kitti.Dataset(synth_root)
    for frame in data.ids("val"):
        lines = [line + " 0.9" for line in (synth_root / "training" / "label_2" / f"{frame}.txt").read_text().splitlines()
                 if not line.startswith("DontCare")]
        (run / "candidates_val" / f"{frame}.txt").write_text("\n".join(lines) + "\n")
    assert coverage.main(["--config", "demo", "--data-root", str(synth_root), "--run", str(run),
                          "--train-frames", "4", "--out", str(tmp_path / "out")]) == 0
    result = json.loads((tmp_path / "out" / "coverage.json").read_text())
    reached = [c for c in result["candidates"].values() if c["objects"]]
    assert reached and all(c["reached_0.7"] == 1.0 for c in reached)
    assert result["separation"]["false_positives"] == 0
    assert sum(t["objects"] for t in result["targets"].values()) > 0
    assert "reached at 0.5" in capsys.readouterr().out


def test_a_missing_candidates_folder_is_a_clear_error(synth_root, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        coverage.main(["--config", "demo", "--data-root", str(synth_root), "--run", str(tmp_path / "nothing")])
    assert exit_.value.code == 2
    assert "candidates_val" in capsys.readouterr().err
