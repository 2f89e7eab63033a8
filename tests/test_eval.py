"""The evaluator: hand-worked cases, and the vectorised matcher against a loop-by-loop
transcription of the devkit's computeStatistics on random frames."""
import dataclasses
import json

import numpy as np
import pytest

import kitti
from kitti import eval as ke
from kitti.io import Object3D


def car(x1=100, y1=100, x2=200, y2=180, z=20.0, x=0.0, score=None, type_="Car", occ=0, trunc=0.0, ry=0.0):
    return Object3D(type_, trunc, occ, 0.0, (x1, y1, x2, y2), 1.5, 1.6, 3.9, x, 1.6, z, ry, score)


def ap(gts, dets, cls="Car", metric="bbox", key="r40", protocol="official"):
    """AP of the frames repeated 41 times: the devkit samples 41 thresholds along recall, one
    per true positive at most, so a curve needs at least 41 ground-truth objects to fill."""
    return ke.evaluate_frames(gts * 41, dets * 41, protocol)[key][cls][metric]


def test_too_few_objects_leave_the_curve_short():
    # One object: one threshold, precision only at recall 0 -> R11 = 100/11, R40 = 0 (devkit).
    result = ke.evaluate_frames([[car()]], [[car(score=0.9)]])
    assert result["r11"]["Car"]["bbox"][0] == pytest.approx(100 / 11, abs=1e-3)
    assert result["r40"]["Car"]["bbox"][0] == 0


def test_one_box_found_is_100():
    assert ap([[car()]], [[car(score=0.9)]]) == [100, 100, 100]
    assert ap([[car()]], [[car(score=0.9)]], metric="bev", key="r11") == [100, 100, 100]


def test_no_detection_is_0():
    assert ap([[car()]], [[]]) == [0, 0, 0]


def test_duplicate_is_a_false_positive():
    # A duplicate scoring lower than the match is cut off by the threshold: AP 100.
    assert ap([[car()]], [[car(score=0.9), car(score=0.5)]]) == [100, 100, 100]
    # An equally scored duplicate is a false positive at every threshold: precision 1/2.
    assert ap([[car()]], [[car(score=0.9), car(score=0.9)]]) == [50, 50, 50]


def test_dont_care_overlap_is_not_a_false_positive():
    dc = Object3D("DontCare", -1, -1, -10, (300, 100, 400, 180), -1, -1, -1, -1000, -1000, -1000, -10)
    stray = car(310, 110, 390, 170, z=40, x=10, score=0.99)
    assert ap([[car(), dc]], [[stray, car(score=0.5)]]) == [100, 100, 100]
    assert ap([[car()]], [[stray, car(score=0.5)]]) == [50, 50, 50]


def test_detection_too_small_is_ignored():
    tiny = car(500, 100, 520, 120, z=50, x=15, score=0.99)     # 20 px high: under every minimum
    assert ap([[car()]], [[tiny, car(score=0.5)]]) == [100, 100, 100]


def test_neighbouring_class_is_ignored():
    van = car(300, 100, 400, 180, z=30, x=8, type_="Van")
    det_on_van = car(300, 100, 400, 180, z=30, x=8, score=0.99)
    assert ap([[car(), van]], [[det_on_van, car(score=0.5)]]) == [100, 100, 100]
    truck = car(300, 100, 400, 180, z=30, x=8, type_="Truck")   # not a neighbour of Car
    assert ap([[car(), truck]], [[det_on_van, car(score=0.5)]])[0] < 100


def test_difficulty_by_height_occlusion_truncation():
    small = car(100, 100, 200, 130)               # 30 px: moderate and hard, not easy
    occluded = car(300, 100, 400, 180, z=30, x=8, occ=2)   # hard only
    gts = [[small, occluded]]
    dets = [[car(100, 100, 200, 130, score=0.9), car(300, 100, 400, 180, z=30, x=8, score=0.8)]]
    easy, moderate, hard = ap(gts, dets)
    assert easy == 0 and moderate == 100 and hard == 100


def test_paper_protocol_is_class_agnostic_with_per_class_iou():
    ped = Object3D("Pedestrian", 0, 0, 0, (100, 100, 130, 180), 1.7, 0.6, 0.8, 0, 1.6, 15, 0)
    # A detection 0.15 m off: BEV IoU about 0.55 -> a hit at 0.4 (paper), a miss at 0.5+ for Car.
    det = Object3D("Object", 0, 0, 0, (100, 100, 130, 180), 1.7, 0.6, 0.8, 0.15, 1.6, 15, 0, 0.9)
    iou = kitti.bev_iou(ke.camera_bev_rects(np.array([det.box3d])), ke.camera_bev_rects(np.array([ped.box3d])))[0, 0]
    assert 0.4 < iou < 0.7
    assert ap([[ped]], [[det]], "All", "bev", protocol="paper") == [100, 100, 100]
    assert ap([[ped]], [[det]], "Pedestrian", "bev", protocol="paper") == [100, 100, 100]
    assert ap([[ped]], [[det]], "Pedestrian", "bev") == [0, 0, 0]


# ---- a direct transcription of the devkit, loop by loop, as the reference ----

def reference_statistics(ov, ig_gt, ig_det, scores, alpha_gt, alpha_det, dc_ov, min_ov, thresh, compute_fp, use_dc):
    G, D = len(ig_gt), len(ig_det)
    assigned = [False] * D
    ignored_threshold = [s < thresh for s in scores]
    tp = fp = fn = 0
    sim, tps = 0.0, []
    for i in range(G):
        if ig_gt[i] == -1:
            continue
        det_idx, valid, max_ov, assigned_ignored = -1, -10000000, 0.0, False
        for j in range(D):
            if ig_det[j] == -1 or assigned[j] or ignored_threshold[j]:
                continue
            o = ov[j, i]
            if not compute_fp and o > min_ov and scores[j] > valid:
                det_idx, valid = j, scores[j]
            elif compute_fp and o > min_ov and (o > max_ov or assigned_ignored) and ig_det[j] == 0:
                max_ov, det_idx, valid, assigned_ignored = o, j, 1, False
            elif compute_fp and o > min_ov and valid == -10000000 and ig_det[j] == 1:
                det_idx, valid, assigned_ignored = j, 1, True
        if valid == -10000000 and ig_gt[i] == 0:
            fn += 1
        elif valid != -10000000 and (ig_gt[i] == 1 or ig_det[det_idx] == 1):
            assigned[det_idx] = True
        elif valid != -10000000:
            tp += 1
            tps.append(scores[det_idx])
            sim += (1 + np.cos(alpha_gt[i] - alpha_det[det_idx])) / 2
            assigned[det_idx] = True
    if compute_fp:
        for j in range(D):
            if not (assigned[j] or ig_det[j] == -1 or ig_det[j] == 1 or ignored_threshold[j]):
                fp += 1
        if use_dc:
            for c in range(dc_ov.shape[1]):
                for j in range(D):
                    if assigned[j] or ig_det[j] in (-1, 1) or ignored_threshold[j]:
                        continue
                    if dc_ov[j, c] > min_ov:
                        assigned[j] = True
                        fp -= 1
    return tp, fp, sim, tps


def overlaps_of(f, metric):
    return f.overlaps[metric][0][:len(f.det_score), :len(f.gt_alpha)]


def reference_ap(frames, cls, difficulty, metric):
    """frames: one kitti.eval.Labels per frame."""
    flags = [ke.ignore_flags(f, cls, difficulty, "official") for f in frames]
    min_ov = ke.OFFICIAL[cls]
    scores, n_gt = [], 0
    for f, (ig, idet) in zip(frames, flags):
        n_gt += int((ig == 0).sum())
        scores += reference_statistics(overlaps_of(f, metric), ig, idet, f.det_score, f.gt_alpha, f.det_alpha,
                                       f.dc_overlap[:, None], min_ov, 0, False, False)[3]
    if n_gt == 0:
        return np.zeros(41), np.zeros(41)
    thresholds = ke.thresholds_along_recall(np.array(scores), n_gt)
    prec, aos = np.zeros(41), np.zeros(41)
    for t, thr in enumerate(thresholds):
        tp = fp = sim = 0
        for f, (ig, idet) in zip(frames, flags):
            a, b, c, _ = reference_statistics(overlaps_of(f, metric), ig, idet, f.det_score, f.gt_alpha, f.det_alpha,
                                              f.dc_overlap[:, None], min_ov, thr, True, metric == "bbox")
            tp, fp, sim = tp + a, fp + b, sim + c
        prec[t] = tp / (tp + fp) if tp + fp else 0
        aos[t] = sim / (tp + fp) if tp + fp else 0
    return np.maximum.accumulate(prec[::-1])[::-1], np.maximum.accumulate(aos[::-1])[::-1]


def random_frames(rng, n):
    types = ["Car", "Car", "Car", "Van", "Pedestrian", "Cyclist", "Person_sitting", "Truck"]
    gts, dets = [], []
    for _ in range(n):
        g = []
        for _ in range(rng.integers(0, 6)):
            x, z = rng.uniform(-10, 10), rng.uniform(5, 40)
            u, v = rng.uniform(0, 1100), rng.uniform(100, 200)
            hgt = rng.uniform(15, 120)
            g.append(Object3D(str(rng.choice(types)), float(rng.choice([0, 0.2, 0.4, 0.6])), int(rng.integers(0, 3)),
                              float(rng.uniform(-3, 3)), (u, v, u + hgt * 1.5, v + hgt), 1.5, 1.6, 3.9, x, 1.6, z,
                              float(rng.uniform(-3, 3))))
        if rng.random() < 0.5:
            u = rng.uniform(0, 1100)
            g.append(Object3D("DontCare", -1, -1, -10, (u, 150, u + 60, 200), -1, -1, -1, -1000, -1000, -1000, -10))
        d = []
        for o in g:
            if o.type == "DontCare" or rng.random() < 0.2:
                continue
            for _ in range(rng.integers(1, 3)):
                j = rng.normal(0, 0.15, 4) * (o.box2d[3] - o.box2d[1]) * 0.3
                d.append(Object3D(str(rng.choice(["Car", "Car", "Pedestrian", "Cyclist"])), 0, 0,
                                  o.alpha + rng.normal(0, 0.3), tuple(np.array(o.box2d) + j), o.h, o.w, o.l,
                                  o.x + rng.normal(0, 0.3), o.y, o.z + rng.normal(0, 0.3), o.ry + rng.normal(0, 0.2),
                                  float(rng.uniform(0, 1))))
        for _ in range(rng.integers(0, 3)):
            u, hgt = rng.uniform(0, 1100), rng.uniform(10, 80)
            d.append(Object3D(str(rng.choice(["Car", "Pedestrian", "Cyclist"])), 0, 0, 0, (u, 150, u + hgt, 150 + hgt),
                              1.5, 1.6, 3.9, rng.uniform(-10, 10), 1.6, rng.uniform(5, 40), 0, float(rng.uniform(0, 1))))
        gts.append(g)
        dets.append(d)
    return gts, dets


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_vectorised_equals_devkit_loops(seed):
    gts, dets = random_frames(np.random.default_rng(seed), 40)
    frames = [ke.flatten([g], [d]) for g, d in zip(gts, dets)]
    result = ke.evaluate_frames(gts, dets, "official")
    for cls in ke.OFFICIAL:
        for metric in ke.METRICS:
            for diff in range(3):
                prec, aos = reference_ap(frames, cls, diff, metric)
                for key, points in (("r11", 11), ("r40", 40)):
                    assert result[key][cls][metric][diff] == pytest.approx(ke.average_precision(prec, points), abs=1e-3)
                    if metric == "bbox":
                        assert result[key][cls]["aos"][diff] == pytest.approx(ke.average_precision(aos, points), abs=1e-3)


@pytest.mark.slow
def test_cli_json_and_curves(sample_root, tmp_path):
    # Ground truth against itself: every metric agrees (all overlaps are 1). Six frames hold
    # too few objects to fill the 41-point curve, so AP is low (see the test above).
    det = tmp_path / "det"
    det.mkdir()
    data = kitti.Dataset(sample_root)
    for frame in data.ids("sample"):
        objs = [Object3D(**{**o.__dict__, "score": 1.0}) for o in data.labels(frame) if o.type != "DontCare"]
        kitti.write_labels(det / f"{frame}.txt", objs)
    out = tmp_path / "eval.json"
    assert ke.main(["--gt-dir", str(sample_root / "training/label_2"), "--det-dir", str(det),
                    "--split", "sample", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["protocol"] == "official" and set(result["r11"]) == {"Car", "Pedestrian", "Cyclist"}
    for cls in ("Car", "Pedestrian"):
        r = result["r40"][cls]
        assert r["bbox"] == r["aos"] == r["bev"] == r["3d"] and r["bbox"][2] > 0
    assert out.with_suffix(".png").is_file()
    assert ke.main(["--gt-dir", str(sample_root / "training/label_2"), "--det-dir", str(det),
                    "--protocol", "paper", "--json", str(out)]) == 0
    paper = json.loads(out.read_text())
    assert paper["protocol"] == "paper" and paper["r11"]["All"]["bev"][1] > result["r11"]["Car"]["bev"][1]


def test_malformed_result_file(tmp_path, sample_root, capsys):
    det = tmp_path / "det"
    det.mkdir()
    (det / "000001.txt").write_text("Car 0 0 0 1 2 3 4 1.5 1.6 3.9 1 1.6 20 0\n")   # no score
    code = ke.main(["--gt-dir", str(sample_root / "training/label_2"), "--det-dir", str(det), "--split", "sample"])
    assert code == 2 and "000001.txt, line 1: no score column" in capsys.readouterr().err


def test_other_classes_are_ignored_not_errors():
    tram = Object3D("Tram", 0, 0, 0, (100, 100, 200, 180), 3, 2.5, 15, 0, 1.6, 20, 0, 0.9)
    assert ap([[car()]], [[tram, car(score=0.5)]]) == [100, 100, 100]


def test_class_recall_counts_found_and_named_objects():
    ped = Object3D("Pedestrian", 0, 0, 0, (300, 100, 330, 180), 1.7, 0.6, 0.8, 5.0, 1.6, 15, 0)
    far_car = car(x=-5.0)
    hard = car(x=10.0, occ=2)                       # not moderate: never counted
    dets = [car(score=0.9, type_="Car"),            # finds the first car, right class
            car(x=-5.0, score=0.8, type_="Van"),    # finds the second, wrong class
            car(x=-5.0, score=0.95, type_="Car"),   # ... but this higher-scored one takes it first
            Object3D("Pedestrian", 0, 0, 0, (300, 100, 330, 180), 1.7, 0.6, 0.8, 5.6, 1.6, 15, 0, 0.7)]  # 0.6 m off
    result = ke.class_recall([[car(), far_car, hard, ped]], [dets])
    assert result["objects"] == 3
    assert result["found"] == pytest.approx(2 / 3) and result["named"] == pytest.approx(2 / 3)
    assert result["per_class"]["Pedestrian"] == {"objects": 1, "found": 0.0, "named": 0.0}
    assert result["per_class"]["Truck"]["objects"] == 0 and result["per_class"]["Truck"]["named"] is None
    wrong = [car(score=0.9, type_="Truck")]
    assert ke.class_recall([[car()]], [wrong])["found"] == 1.0
    assert ke.class_recall([[car()]], [wrong])["named"] == 0.0
    assert ke.class_recall([[car()]], [[]])["found"] == 0.0


def test_operating_points_pick_the_threshold_of_the_best_f1():
    """41 frames, each a found car at 0.9 and a stray box; the strays score 0.95 in 10 frames and
    0.5 in the rest. At 0.9 precision 41/51, recall 1 (F1 0.89); at 0.5, 41/82 (F1 0.67); the
    best F1 is at 0.9, and what the curve reports matches the hand count."""
    stray = lambda s: car(600, 100, 700, 180, z=30, x=10, score=s)
    gts = [[car()] for _ in range(41)]
    dets = [[car(score=0.9), stray(0.95 if i < 10 else 0.5)] for i in range(41)]
    points = ke.operating_points(gts, dets, cls="Car", metric="bev", protocol="official")
    assert points["best_f1_threshold"] == pytest.approx(0.9)
    i = points["thresholds"].index(0.9)
    assert points["precision"][i] == pytest.approx(41 / 51) and points["recall"][i] == 1
    assert points["best_f1"] == pytest.approx(2 * (41 / 51) / (1 + 41 / 51))


def test_score_separation_is_the_auroc_of_matched_against_false_positives():
    """Matched 0.9, 0.6 (a duplicate of the first car at 0.8 is a false positive, as is a box on
    nothing at 0.7): of the 2 x 2 pairs, matched outscores false in 0.9>0.8, 0.9>0.7 only: 2/4."""
    gts = [[car(), car(x=-5.0)]]
    dets = [[car(score=0.9), car(score=0.8), car(x=-5.0, score=0.6), car(x=12.0, score=0.7)]]
    sep = ke.score_separation(gts, dets)
    assert (sep["matched"], sep["false_positives"]) == (2, 2)
    assert sep["auroc"] == pytest.approx(0.5)
    assert sep["matched_median_score"] == pytest.approx(0.75) and sep["false_positive_median_score"] == pytest.approx(0.75)
    ranked = [[car(score=0.9), car(x=-5.0, score=0.8), car(x=12.0, score=0.2)]]
    assert ke.score_separation(gts, ranked)["auroc"] == 1.0                  # every match above every false one
    tied = [[car(score=0.5), car(x=12.0, score=0.5)]]
    assert ke.score_separation([[car()]], tied)["auroc"] == 0.5              # a tie counts half
    assert ke.score_separation([[car()]], [[car(score=0.9)]])["auroc"] is None


def test_eval_of_a_named_split_on_a_root_without_imagesets_takes_the_shipped_split(unzipped_root, tmp_path, capsys):
    """`kitti.eval --split val` on a root as KITTI's zips unpack it: the standard val split shipped here,
    kept to the frames the root holds and said in one line: the same figures as a file listing those four."""
    from kitti.eval import main
    dets = tmp_path / "dets"
    dets.mkdir()
    labels = unzipped_root / "training" / "label_2"
    for f in labels.iterdir():
        rows = [o for o in kitti.read_labels(f) if o.type != "DontCare"]
        kitti.write_labels(dets / f.name, [dataclasses.replace(o, score=0.9) for o in rows])
    assert main(["--gt-dir", str(labels), "--det-dir", str(dets), "--split", "val", "--protocol", "paper",
                 "--json", str(tmp_path / "val.json")]) in (0, None)
    notes = [line for line in capsys.readouterr().err.splitlines() if "has no ImageSets/" in line]
    assert len(notes) == 1 and "split 'val' is the standard one" in notes[0] and "4 of them in this root" in notes[0]
    listed = tmp_path / "val4.txt"
    listed.write_text("000001\n000002\n000004\n000005\n")
    main(["--gt-dir", str(labels), "--det-dir", str(dets), "--split", str(listed), "--protocol", "paper",
          "--json", str(tmp_path / "listed.json")])
    figures = lambda name: {k: v for k, v in json.loads((tmp_path / name).read_text()).items() if k != "seconds"}
    assert figures("val.json") == figures("listed.json") and figures("val.json")["frames"] == 4


def test_a_detection_folder_without_the_frames_results_is_an_error_and_a_partial_one_a_note(sample_root, tmp_path,
                                                                                            capsys):
    from kitti.eval import load_folders
    labels = sample_root / "training" / "label_2"
    (tmp_path / "unrelated.txt").write_text("")
    with pytest.raises(FileNotFoundError, match=r"holds none of the 6 frames' result files \(000000.txt, ...\)"):
        load_folders(labels, tmp_path)                  # the wrong folder: never six frames scored as empty
    car = next(o for o in kitti.read_labels(labels / "000003.txt") if o.type == "Car")
    kitti.write_labels(tmp_path / "000003.txt", [dataclasses.replace(car, score=0.9)])
    kitti.write_labels(tmp_path / "000004.txt", [])     # predict's file for a frame where it found nothing
    ids, _, dets = load_folders(labels, tmp_path)
    assert [len(d) for d in dets] == [0, 0, 0, 1, 0, 0] and dets[3][0].score == 0.9
    assert "has no result file for 4 of the 6 frames (000000.txt, ...)" in capsys.readouterr().err
