"""KITTI object evaluation: the official protocol (2D, AOS, BEV, 3D; R11 and R40) and the paper's.

python -m kitti.eval --gt-dir G --det-dir D [--split FILE_OR_NAME] [--protocol official|paper] [--json OUT]

The rules are those of KITTI's devkit (evaluate_object_3d_offline.cpp): per class and
difficulty, ground truth of the class that is too small, too occluded or too truncated,
and ground truth of the neighbouring class (Van for Car, Person_sitting for Pedestrian), is
"ignored" (a detection on it is neither right nor wrong); detections lower than the
difficulty's minimum height are ignored likewise; detections inside DontCare regions do not
count as false positives (2D metric). Detections are matched greedily to ground truth; 41
score thresholds sampled along recall give the precision curve, interpolated (the maximum
precision at any higher recall), averaged at 11 recall points (R11: 0, 0.1, ..., 1) or at 40
(R40: 1/40, ..., 1). Everything is vectorised over frames and thresholds at once.
"""
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .geometry import camera_bev_rects
from .io import KITTI_TYPES, check_frame_id, read_labels, save_figure_atomic, write_text_atomic
from .iou import bev_iou_pairs, box2d_iou_pairs, camera_vertical_extent, iou_3d_pairs

MIN_HEIGHT = (40, 25, 25)
MAX_OCCLUSION = (0, 1, 2)
MAX_TRUNCATION = (0.15, 0.3, 0.5)
DIFFICULTIES = ("easy", "moderate", "hard")
METRICS = ("bbox", "bev", "3d")
N_SAMPLE_PTS = 41
OFFICIAL = {"Car": 0.7, "Pedestrian": 0.5, "Cyclist": 0.5}
OFFICIAL_NEIGHBOURS = {"Car": {"Van"}, "Pedestrian": {"Person_sitting"}, "Cyclist": set()}
PAPER = {"Car": 0.7, "Van": 0.7, "Truck": 0.7, "Pedestrian": 0.4, "Cyclist": 0.4}
PAPER_NEIGHBOURS = {"Misc", "Tram", "Person_sitting"}
PAPER_DONTCARE_OVERLAP = 0.5


@dataclass
class Labels:
    """Every frame's ground truth and detections as flat arrays, and per metric the overlaps of
    each frame's detections with its ground truth, padded to (frames, max dets, max gts)."""
    gt_frame: np.ndarray
    gt_slot: np.ndarray
    gt_type: np.ndarray
    gt_height: np.ndarray
    gt_occ: np.ndarray
    gt_trunc: np.ndarray
    gt_alpha: np.ndarray
    det_frame: np.ndarray
    det_slot: np.ndarray
    det_type: np.ndarray
    det_height: np.ndarray
    det_score: np.ndarray
    det_alpha: np.ndarray
    dc_overlap: np.ndarray      # (D,) largest share of each detection's area inside a DontCare region
    overlaps: dict = field(default_factory=dict)
    frames: int = 0


def _flat(frames, pick, dtype=np.float64, width=None):
    values = [pick(o) for objs in frames for o in objs]
    shape = (-1, width) if width else (-1,)
    return np.array(values, dtype=dtype).reshape(shape)


def _slots(frames):
    counts = np.array([len(f) for f in frames], dtype=np.int64)
    frame = np.repeat(np.arange(len(frames)), counts)
    slot = np.arange(len(frame)) - np.repeat(np.cumsum(counts) - counts, counts)
    return frame, slot, counts


def _frame_pairs(a_frame, b_frame, n_frames):
    """Indices (i, j) of every a-b pair that share a frame."""
    b_counts = np.bincount(b_frame, minlength=n_frames)
    b_start = np.cumsum(b_counts) - b_counts
    reps = b_counts[a_frame]
    i = np.repeat(np.arange(len(a_frame)), reps)
    within = np.arange(len(i)) - np.repeat(np.cumsum(reps) - reps, reps)
    return i, b_start[a_frame[i]] + within


def flatten(gt_objects, det_objects):
    care = [[o for o in g if o.type != "DontCare"] for g in gt_objects]
    dont = [[o for o in g if o.type == "DontCare"] for g in gt_objects]
    gt_frame, gt_slot, gt_counts = _slots(care)
    det_frame, det_slot, det_counts = _slots(det_objects)
    dc_frame, _, _ = _slots(dont)
    F = len(gt_objects)
    labels = Labels(gt_frame, gt_slot, _flat(care, lambda o: o.type, object),
                    _flat(care, lambda o: o.box2d[3] - o.box2d[1]), _flat(care, lambda o: o.occlusion),
                    _flat(care, lambda o: o.truncation), _flat(care, lambda o: o.alpha),
                    det_frame, det_slot, _flat(det_objects, lambda o: o.type.lower(), object),
                    _flat(det_objects, lambda o: o.box2d[3] - o.box2d[1]), _flat(det_objects, lambda o: o.score),
                    _flat(det_objects, lambda o: o.alpha), np.zeros(len(det_frame)), frames=F)
    g2d, d2d = _flat(care, lambda o: o.box2d, width=4), _flat(det_objects, lambda o: o.box2d, width=4)
    g3d, d3d = _flat(care, lambda o: o.box3d, width=7), _flat(det_objects, lambda o: o.box3d, width=7)
    i, j = _frame_pairs(det_frame, gt_frame, F)
    pair_overlaps = {
        "bbox": box2d_iou_pairs(d2d[i], g2d[j]),
        "bev": bev_iou_pairs(camera_bev_rects(d3d[i]), camera_bev_rects(g3d[j])),
        "3d": iou_3d_pairs(camera_bev_rects(d3d[i]), camera_vertical_extent(d3d[i]),
                           camera_bev_rects(g3d[j]), camera_vertical_extent(g3d[j]))}
    D, G = max(det_counts.max(initial=0), 1), max(gt_counts.max(initial=0), 1)
    for metric, values in pair_overlaps.items():
        padded = np.zeros((F, D, G))
        padded[det_frame[i], det_slot[i], gt_slot[j]] = values
        labels.overlaps[metric] = padded
    k, c = _frame_pairs(det_frame, dc_frame, F)
    ioa = box2d_iou_pairs(d2d[k], _flat(dont, lambda o: o.box2d, width=4)[c], criterion=0)
    np.maximum.at(labels.dc_overlap, k, ioa)
    return labels


def too_hard_for(occlusion, truncation, height, difficulty):
    """Ground truth beyond a difficulty: too occluded, too truncated or lower than its minimum height."""
    return ((np.asarray(occlusion) > MAX_OCCLUSION[difficulty]) | (np.asarray(truncation) > MAX_TRUNCATION[difficulty])
            | (np.trunc(height) < MIN_HEIGHT[difficulty]))


def ignore_flags(labels, cls, difficulty, protocol):
    """ignored_gt (G,) and ignored_det (D,) in {0 counted, 1 ignored, -1 not this class} (devkit)."""
    if protocol == "official":
        valid = np.where(labels.gt_type == cls, 1,
                         np.where(np.isin(labels.gt_type, list(OFFICIAL_NEIGHBOURS[cls])), 0, -1))
        det_valid = labels.det_type == cls.lower()
    else:  # the paper's: class-agnostic detections; the other evaluated classes are neighbours
        targets = PAPER if cls == "All" else {cls: PAPER[cls]}
        others = (set(PAPER) - set(targets)) | PAPER_NEIGHBOURS
        valid = np.where(np.isin(labels.gt_type, list(targets)), 1,
                         np.where(np.isin(labels.gt_type, list(others)), 0, -1))
        det_valid = np.ones(len(labels.det_type), bool)
    too_hard = too_hard_for(labels.gt_occ, labels.gt_trunc, labels.gt_height, difficulty)
    ignored_gt = np.where((valid == 1) & ~too_hard, 0, np.where((valid == 0) | ((valid == 1) & too_hard), 1, -1))
    ignored_det = np.where(np.trunc(np.abs(labels.det_height)) < MIN_HEIGHT[difficulty], 1, np.where(det_valid, 0, -1))
    return ignored_gt, ignored_det


def gt_min_overlap(labels, cls, protocol):
    if protocol == "official":
        return np.full(len(labels.gt_type), OFFICIAL[cls])
    return np.array([PAPER.get(t, 0.5) for t in labels.gt_type], dtype=np.float64)


@dataclass
class Batch:
    """Padded arrays over frames: matchable detections only (others can only be false positives)."""
    overlap: np.ndarray     # (F, G, D)
    min_overlap: np.ndarray  # (F, G)
    ignored_gt: np.ndarray  # (F, G), padding -1
    ignored_det: np.ndarray  # (F, D), padding -1
    score: np.ndarray       # (F, D)
    dc_covered: np.ndarray  # (F, D)
    gt_alpha: np.ndarray    # (F, G)
    det_alpha: np.ndarray   # (F, D)
    free_fp_scores: np.ndarray  # scores of counted detections that match no ground truth at all
    n_gt: int


def _pad(frame, slot, values, shape, fill):
    out = np.full(shape, fill, dtype=np.asarray(values).dtype)
    out[frame, slot] = values
    return out


def _compact(keep, *arrays):
    """Move the kept columns of every row to the left and cut to the longest row; columns past a
    row's own count hold leftovers (compact `keep` itself to know which)."""
    width = max(int(keep.sum(1).max(initial=0)), 1)
    order = np.argsort(~keep, axis=1, kind="stable")[:, :width]
    return [np.take_along_axis(a, order if a.ndim == 2 else order[:, :, None], 1) for a in arrays]


def make_batch(labels, cls, difficulty, metric, protocol, dc_threshold):
    ig, idet = ignore_flags(labels, cls, difficulty, protocol)
    mo = gt_min_overlap(labels, cls, protocol)
    F, D, G = labels.overlaps[metric].shape
    covered = labels.dc_overlap > (dc_threshold if metric == "bbox" else np.inf)
    ig_p = _pad(labels.gt_frame, labels.gt_slot, ig.astype(np.int8), (F, G), -1)
    mo_p = _pad(labels.gt_frame, labels.gt_slot, mo, (F, G), 1.0)
    idet_p = _pad(labels.det_frame, labels.det_slot, idet.astype(np.int8), (F, D), -1)
    ov = labels.overlaps[metric]                                                   # (F, D, G)
    matchable = (idet_p != -1) & ((ov > mo_p[:, None, :]) & (ig_p != -1)[:, None, :]).any(-1)
    flat_matchable = matchable[labels.det_frame, labels.det_slot]
    free = labels.det_score[(idet == 0) & ~flat_matchable & ~covered]
    rows = np.nonzero(matchable.any(1))[0]
    ov, ig_p, mo_p, idet_p, matchable = ov[rows], ig_p[rows], mo_p[rows], idet_p[rows], matchable[rows]
    score_p = _pad(labels.det_frame, labels.det_slot, labels.det_score, (F, D), -np.inf)[rows]
    cov_p = _pad(labels.det_frame, labels.det_slot, covered, (F, D), False)[rows]
    det_alpha = _pad(labels.det_frame, labels.det_slot, labels.det_alpha, (F, D), 0.0)[rows]
    gt_alpha = _pad(labels.gt_frame, labels.gt_slot, labels.gt_alpha, (F, G), 0.0)[rows]
    ig_p, mo_p, gt_alpha, ov_g = _compact(ig_p != -1, ig_p, mo_p, gt_alpha, np.swapaxes(ov, 1, 2))
    kept, idet_p, score_p, cov_p, det_alpha, ov_gd = _compact(matchable, matchable, idet_p, score_p, cov_p,
                                                              det_alpha, np.swapaxes(ov_g, 1, 2))
    idet_p = np.where(kept, idet_p, -1)            # rows with fewer matchable detections: padding
    score_p = np.where(kept, score_p, -np.inf)
    return Batch(np.swapaxes(ov_gd, 1, 2), mo_p, ig_p, idet_p, score_p, cov_p,
                 gt_alpha, det_alpha, np.sort(free), int((ig == 0).sum()))


def match(b, thresholds, compute_fp):
    """The devkit's computeStatistics for every frame and threshold at once.
    Returns tp, fp (matchable detections only), similarity (T,) and the tp scores (pass 1)."""
    F, G, D = b.overlap.shape
    T = len(thresholds)
    active = b.score[:, None, :] >= thresholds[None, :, None]                     # (F, T, D)
    assigned = np.zeros((F, T, D), bool)
    tp = np.zeros((F, T), np.int64)
    similarity = np.zeros((F, T))
    tp_scores = []
    frames = np.arange(F)[:, None]
    for i in range(G):
        ig = b.ignored_gt[:, i]
        ov = b.overlap[:, i, :]
        cand = (~assigned & active & (b.ignored_det != -1)[:, None] & (ov > b.min_overlap[:, i, None])[:, None]
                & (ig != -1)[:, None, None])
        if compute_fp:
            counted = cand & (b.ignored_det == 0)[:, None]
            pick_counted = np.where(counted, ov[:, None], -1.0).argmax(-1)
            ignored_c = cand & (b.ignored_det == 1)[:, None]
            det = np.where(counted.any(-1), pick_counted, ignored_c.argmax(-1))
        else:
            det = np.where(cand, b.score[:, None], -np.inf).argmax(-1)
        found = cand.any(-1)                                                       # (F, T)
        det_ignored = np.take_along_axis(b.ignored_det, det, 1) == 1
        is_tp = found & (ig != 1)[:, None] & ~det_ignored
        assigned[frames, np.arange(T)[None], det] |= found
        tp += is_tp
        if not compute_fp:
            tp_scores.append(np.take_along_axis(b.score, det, 1)[is_tp])
        delta = b.gt_alpha[:, i, None] - np.take_along_axis(b.det_alpha, det, 1)
        similarity += np.where(is_tp, (1 + np.cos(delta)) / 2, 0)
    fp = (~assigned & active & (b.ignored_det == 0)[:, None] & ~b.dc_covered[:, None]).sum(-1)
    scores = np.concatenate(tp_scores) if tp_scores else np.zeros(0)
    return tp.sum(0), fp.sum(0), similarity.sum(0), scores


def thresholds_along_recall(scores, n_gt):
    """The devkit's getThresholds: scores of true positives at 41 evenly spaced recalls."""
    scores = np.sort(scores)[::-1]
    chosen, current = [], 0.0
    for i, s in enumerate(scores):
        left = (i + 1) / n_gt
        right = (i + 2) / n_gt if i < len(scores) - 1 else left
        if (right - current) < (current - left) and i < len(scores) - 1:
            continue
        chosen.append(s)
        current += 1 / (N_SAMPLE_PTS - 1.0)
    return np.array(chosen)


def _statistics(b):
    """The devkit's sampled score thresholds with tp, fp and orientation similarity at each."""
    _, _, _, scores = match(b, np.zeros(1), compute_fp=False)
    thresholds = thresholds_along_recall(scores, b.n_gt)
    if len(thresholds) == 0:
        return thresholds, np.zeros(0), np.zeros(0), np.zeros(0)
    tp, fp, sim, _ = match(b, thresholds, compute_fp=True)
    fp = fp + (len(b.free_fp_scores) - np.searchsorted(b.free_fp_scores, thresholds, side="left"))
    return thresholds, tp, fp, sim


def precision_curves(labels, cls, difficulty, metric, protocol, dc_threshold):
    """Interpolated precision (and AOS) at the 41 recall samples; zeros past the last."""
    b = make_batch(labels, cls, difficulty, metric, protocol, dc_threshold)
    precision, orientation = np.zeros(N_SAMPLE_PTS), np.zeros(N_SAMPLE_PTS)
    if b.n_gt == 0:
        return precision, orientation
    thresholds, tp, fp, sim = _statistics(b)
    k = len(thresholds)
    precision[:k] = tp / np.maximum(tp + fp, 1)
    orientation[:k] = sim / np.maximum(tp + fp, 1)
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    orientation = np.maximum.accumulate(orientation[::-1])[::-1]
    return precision, orientation


def operating_points(gt_objects, det_objects, cls="All", difficulty=1, metric="bev", protocol="paper"):
    """The precision-recall curve as score thresholds: at each of the devkit's sampled thresholds
    its (uninterpolated) precision, recall and F1, and the threshold of the best F1 (how a
    detector's default score threshold is chosen here)."""
    labels = flatten(gt_objects, det_objects)
    dc_threshold = OFFICIAL[cls] if protocol == "official" else PAPER_DONTCARE_OVERLAP
    b = make_batch(labels, cls, difficulty, metric, protocol, dc_threshold)
    thresholds, tp, fp, _ = _statistics(b) if b.n_gt else (np.zeros(0),) * 4
    precision = tp / np.maximum(tp + fp, 1)
    recall = tp / max(b.n_gt, 1)
    f1 = 2 * precision * recall / np.maximum(precision + recall, 1e-12)
    best = int(np.argmax(f1)) if len(f1) else None
    return {"class": cls, "difficulty": DIFFICULTIES[difficulty], "metric": metric, "protocol": protocol,
            "thresholds": thresholds.tolist(), "precision": precision.tolist(), "recall": recall.tolist(),
            "f1": f1.tolist(), "best_f1_threshold": None if best is None else float(thresholds[best]),
            "best_f1": None if best is None else float(f1[best])}


def average_precision(precision, points):
    """R11: mean at recall 0, 0.1, ..., 1; R40: mean at recall 1/40, ..., 1; in percent."""
    return 100 * (precision[::4].sum() / 11 if points == 11 else precision[1:].sum() / 40)


def evaluate_frames(gt_objects, det_objects, protocol="official", curves=None):
    """gt_objects, det_objects: lists (one per frame) of Object3D. Returns the JSON structure."""
    labels = flatten(gt_objects, det_objects)
    result = {"protocol": protocol, "r11": {}, "r40": {}}
    if protocol == "official":
        classes, metrics = list(OFFICIAL), ("bbox", "aos", "bev", "3d")
    else:
        classes, metrics = ["All"] + list(PAPER), ("bbox", "bev", "3d")
    for cls in classes:
        dc_threshold = OFFICIAL[cls] if protocol == "official" else PAPER_DONTCARE_OVERLAP
        for key in ("r11", "r40"):
            result[key][cls] = {m: [] for m in metrics}
        for metric in METRICS:
            for d in range(3):
                prec, orient = precision_curves(labels, cls, d, metric, protocol, dc_threshold)
                if curves is not None:
                    curves[(cls, metric, DIFFICULTIES[d])] = prec
                for key, points in (("r11", 11), ("r40", 40)):
                    result[key][cls][metric].append(round(float(average_precision(prec, points)), 4))
                    if metric == "bbox" and "aos" in metrics:
                        result[key][cls]["aos"].append(round(float(average_precision(orient, points)), 4))
    return result


def class_recall(gt_objects, det_objects, difficulty=1):
    """What a fused detector names. Of the ground truth of the paper's five classes at this
    difficulty (default moderate), the share some detection finds (BEV IoU at least the paper's
    threshold for the object's class; each object takes the highest-scored detection still free,
    as the devkit matches) and the share whose detection also carries the object's class.
    Returns {"objects", "found", "named", "per_class": {cls: {...}}}; shares are None without objects."""
    from .iou import bev_iou
    counts = {c: np.zeros(3, dtype=np.int64) for c in PAPER}     # objects, found, named
    for gts, dets in zip(gt_objects, det_objects):
        order = sorted(range(len(dets)), key=lambda k: -dets[k].score)
        dets = [dets[k] for k in order]
        overlap = bev_iou(camera_bev_rects(np.array([d.box3d for d in dets]).reshape(-1, 7)),
                          camera_bev_rects(np.array([g.box3d for g in gts]).reshape(-1, 7)))
        free = np.ones(len(dets), bool)
        for j, g in enumerate(gts):
            if g.type not in PAPER or too_hard_for(g.occlusion, g.truncation, g.box2d[3] - g.box2d[1], difficulty):
                continue
            hits = np.flatnonzero(free & (overlap[:, j] >= PAPER[g.type]))
            counts[g.type] += (1, len(hits) > 0, len(hits) > 0 and dets[hits[0]].type == g.type)
            if len(hits):
                free[hits[0]] = False

    def shares(n, found, named):
        return {"objects": int(n), "found": float(found / n) if n else None, "named": float(named / n) if n else None}
    total = sum(counts.values())
    return {**shares(*total), "per_class": {c: shares(*v) for c, v in counts.items()}}


def score_separation(gt_objects, det_objects):
    """How well the scores rank: each detection is matched (highest score first) to a free labelled
    object of the paper's five classes at the paper's BEV IoU for its class, or is a false positive.
    Returns the AUROC of matched against false-positive scores (the chance that a random matched box
    outscores a random false positive; ties count half), both counts and both medians."""
    from .iou import bev_iou
    matched, false = [], []
    for gts, dets in zip(gt_objects, det_objects):
        gts = [g for g in gts if g.type in PAPER]
        dets = sorted(dets, key=lambda d: -d.score)
        overlap = bev_iou(camera_bev_rects(np.array([d.box3d for d in dets]).reshape(-1, 7)),
                          camera_bev_rects(np.array([g.box3d for g in gts]).reshape(-1, 7)))
        free = np.ones(len(gts), bool)
        for k, d in enumerate(dets):
            hits = np.flatnonzero(free & (overlap[k] >= [PAPER[g.type] for g in gts])) if gts else []
            if len(hits):
                free[hits[np.argmax(overlap[k, hits])]] = False
            (matched if len(hits) else false).append(d.score)
    m, f = np.array(matched), np.array(false)
    if len(m) and len(f):         # per matched score: the false positives below it, ties counted half
        f = np.sort(f)
        auroc = float(np.mean(np.searchsorted(f, m, "left") + np.searchsorted(f, m, "right")) / (2 * len(f)))
    else:
        auroc = None
    median = lambda a: float(np.median(a)) if len(a) else None
    return {"auroc": None if auroc is None else float(auroc), "matched": len(m), "false_positives": len(f),
            "matched_median_score": median(m), "false_positive_median_score": median(f)}


def format_class_recall(named):
    """One sentence for class_recall's result (printed by fusion.py, written by paper_tables.py)."""
    if not named["objects"]:
        return "No moderate ground truth of the five classes here."
    return (f"Of the {named['objects']} moderate objects of the five classes, {100 * named['found']:.1f}% are found "
            f"(paper protocol BEV IoU) and {100 * named['named']:.1f}% found and named with their class.")


def load_folders(gt_dir, det_dir, split=None):
    gt_dir, det_dir = Path(gt_dir), Path(det_dir)
    if not gt_dir.is_dir():
        raise FileNotFoundError(f"ground-truth folder {gt_dir} does not exist")
    if not det_dir.is_dir():
        raise FileNotFoundError(f"detection folder {det_dir} does not exist")
    if split is None:
        ids = [check_frame_id(p.stem) for p in sorted(gt_dir.glob("*.txt"))]
    else:           # the label folder's root: its ImageSets/, or the standard splits where it has none
        from .dataset import Dataset
        ids = Dataset(gt_dir.parent.parent, gt_dir.parent.name).ids(split)
    gts = [read_labels(gt_dir / f"{i}.txt", types=KITTI_TYPES) for i in ids]
    missing = {i for i in ids if not (det_dir / f"{i}.txt").is_file()}
    if ids and len(missing) == len(ids):
        raise FileNotFoundError(f"detection folder {det_dir} holds none of the {len(ids)} frames' result files "
                                f"({ids[0]}.txt, ...): is it the --out of voxelnet_keras.predict or fusion.py?")
    if missing:         # predict writes a file for every frame, an empty one where it found nothing
        print(f"note: {det_dir} has no result file for {len(missing)} of the {len(ids)} frames ({min(missing)}.txt, "
              "...): they count as frames without detections", file=sys.stderr)
    dets = [[] if i in missing else read_labels(det_dir / f"{i}.txt", need_score=True) for i in ids]
    return ids, gts, dets


def format_table(result):
    lines = [f"KITTI evaluation ({result['protocol']} protocol), AP in percent: easy / moderate / hard"]
    for key in ("r11", "r40"):
        lines.append(f"[{key.upper()}]")
        for cls, metrics in result[key].items():
            for metric, values in metrics.items():
                lines.append(f"  {cls:<11} {metric:<5} " + " / ".join(f"{v:6.2f}" for v in values))
    return "\n".join(lines)


def format_operating_points(points):
    lines = [f"{points['class']} {points['difficulty']} {points['metric']} ({points['protocol']} protocol): "
             "threshold  precision  recall  F1"]
    lines += [f"  {t:9.4f}  {p:9.3f}  {r:6.3f}  {f:5.3f}"
              for t, p, r, f in zip(points["thresholds"], points["precision"], points["recall"], points["f1"])]
    if points["best_f1_threshold"] is not None:
        lines.append(f"best F1 {points['best_f1']:.3f} at score threshold {points['best_f1_threshold']:.4f}")
    return "\n".join(lines)


def plot_curves(curves, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    classes = sorted({c for c, _, _ in curves}, key=list(dict.fromkeys(c for c, _, _ in curves)).index)
    fig, axes = plt.subplots(len(classes), 3, figsize=(12, 3 * len(classes)), squeeze=False)
    recall = np.linspace(0, 1, N_SAMPLE_PTS)
    for row, cls in enumerate(classes):
        for col, metric in enumerate(METRICS):
            ax = axes[row, col]
            for diff in DIFFICULTIES:
                ax.plot(recall, curves[(cls, metric, diff)], label=diff)
            ax.set_title(f"{cls} {metric}"), ax.set_xlim(0, 1), ax.set_ylim(0, 1.02)
            ax.set_xlabel("recall"), ax.set_ylabel("precision"), ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure_atomic(fig, path, dpi=90)
    plt.close(fig)


def main(argv=None):
    from .cli import command_parser, out_file
    p = command_parser("python -m kitti.eval",
                       "Evaluate a folder of KITTI result files against the labels: AP (R11 and R40) of the "
                       "official protocol (2D, AOS, BEV, 3D) or of the paper's (class-agnostic BEV, Table 3.1).",
                       "python -m kitti.eval --gt-dir data/kitti/training/label_2 --det-dir results/voxelnet "
                       "--split val --protocol paper --json results/voxelnet/eval.json")
    p.add_argument("--gt-dir", required=True, help="label_2 folder")
    p.add_argument("--det-dir", required=True, help="results folder: <id>.txt with 16 fields, score last")
    p.add_argument("--split", help="ImageSets name or a file of frame ids (default: every file in --gt-dir)")
    p.add_argument("--protocol", choices=["official", "paper"], default="official",
                   help="official: KITTI's per-class rules; paper: class-agnostic, Car/Van/Truck at 0.7, "
                        "Pedestrian/Cyclist at 0.4")
    p.add_argument("--json", type=out_file, help="write the result here (and precision-recall curves beside it as PNG)")
    p.add_argument("--operating-points", metavar="CLASS",
                   help="also print the moderate BEV curve of CLASS (All under --protocol paper) as score "
                        "thresholds with precision, recall and F1, and the threshold of the best F1")
    p.add_argument("--score-separation", action="store_true",
                   help="also print the AUROC of matched boxes' scores against false positives' (paper's IoU)")
    args = p.parse_args(argv)
    try:
        start = time.perf_counter()
        _, gts, dets = load_folders(args.gt_dir, args.det_dir, args.split)
        curves = {}
        result = evaluate_frames(gts, dets, args.protocol, curves)
        if args.operating_points:
            known = ["All", *PAPER] if args.protocol == "paper" else list(OFFICIAL)
            if args.operating_points not in known:
                raise ValueError(f"--operating-points {args.operating_points!r}: one of {', '.join(known)} "
                                 f"under --protocol {args.protocol}")
            result["operating_points"] = operating_points(gts, dets, args.operating_points, protocol=args.protocol)
        if args.score_separation:
            result["score_separation"] = score_separation(gts, dets)
        result["frames"], result["seconds"] = len(gts), round(time.perf_counter() - start, 2)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(format_table(result))
    if args.operating_points:
        print(format_operating_points(result["operating_points"]))
    if args.score_separation:
        sep = result["score_separation"]
        print(f"score separation: AUROC {sep['auroc']} of {sep['matched']} matched boxes (median score "
              f"{sep['matched_median_score']}) against {sep['false_positives']} false positives (median "
              f"{sep['false_positive_median_score']})")
    print(f"{len(gts)} frames in {result['seconds']} s")
    if args.json:
        write_text_atomic(args.json, json.dumps(result, indent=2))
        plot_curves(curves, Path(args.json).with_suffix(".png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
