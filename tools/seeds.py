"""A detector recipe measured the honest way: trained under several seeds, each seed's score
threshold chosen on val, every reported figure from test.

python -m tools.seeds --config demo --data-root S --out R --seeds 0 1 2

Per seed, in R/seed<N>/ (each step skipped where its output is already there, so a rerun resumes):
train (`voxelnet_keras.train`, itself resumable), predict val and test with every box scored at
least CANDIDATE_SCORE, pick the threshold on val (the highest on a 0.01 grid that keeps val's
moderate BEV AP: the boxes it drops cost no AP there), and score test at that threshold, once:
the paper's class-agnostic protocol, BEV and 3D, R11 and R40 (easy / moderate / hard BEV R11, and
the moderate AP of every candidate, no threshold), a 90% bootstrap interval of the moderate BEV AP
over test frames, the same protocol split by the labels' classes (each class's moderate BEV AP,
R11 and R40), how many objects of each class test holds (all, and moderate), and the AUROC of matched
boxes' scores against false positives' over the candidates. Every analysis and choice is made on
val; test only ever meets a recipe here. Prints one row per seed and the mean +- sd (sample) of
each column; writes R/summary.json.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from kitti.cli import command_parser, fail, out_folder, positive_int, random_seed
from kitti.eval import (PAPER, PAPER_DONTCARE_OVERLAP, average_precision, evaluate_frames, flatten, load_folders,
                        precision_curves, score_separation, too_hard_for)
from kitti.io import write_text_atomic
from voxelnet_keras.config import PRECISIONS, load_config
from voxelnet_keras.runio import WEIGHTS_NAME

CANDIDATE_SCORE = 0.05          # predicted boxes kept for choosing the threshold and for the AUROC
THRESHOLD_STEP = 0.01           # the grid the threshold is chosen on
CLASSES = tuple(PAPER)          # the paper's five classes, each scored at its own IoU
BOOTSTRAP = 200                 # resamples of the test frames for the interval of the moderate AP
INTERVAL = 90                   # percent


def above(dets, threshold):
    """Each frame's detections scored at least `threshold`."""
    return [[d for d in frame if d.score >= threshold] for frame in dets]


def moderate_ap(gts, dets, points=11):
    """Moderate BEV AP (R11 or R40) of the paper protocol, class-agnostic."""
    curve, _ = precision_curves(flatten(gts, dets), "All", 1, "bev", "paper", PAPER_DONTCARE_OVERLAP)
    return float(average_precision(curve, points))


def bootstrap_interval(gts, dets, points, resamples=BOOTSTRAP, seed=0):
    """The central INTERVAL% of the moderate AP over test sets drawn from the test frames with replacement."""
    rng = np.random.default_rng(seed)
    draws = [rng.integers(0, len(gts), len(gts)) for _ in range(resamples)]
    values = [moderate_ap([gts[i] for i in d], [dets[i] for i in d], points) for d in draws]
    return [float(v) for v in np.percentile(values, [(100 - INTERVAL) / 2, (100 + INTERVAL) / 2])]


def class_counts(gts):
    """Objects of each of the paper's classes in the split: all of them, and those moderate admits."""
    objects = [o for frame in gts for o in frame if o.type in PAPER]
    moderate = [o for o in objects if not too_hard_for(o.occlusion, o.truncation, o.box2d[3] - o.box2d[1], 1)]
    return {c: {"all": sum(o.type == c for o in objects), "moderate": sum(o.type == c for o in moderate)}
            for c in CLASSES}


def keeping_threshold(gts, dets):
    """The highest threshold on the THRESHOLD_STEP grid at which the moderate AP is at least that of
    every candidate. Raising the threshold cuts the curve's far end, so the AP falls in R11 steps; it
    rises only a little first, where a dropped low-scored box had taken an object from a better-scored
    one (the devkit gives each object the candidate that overlaps it most). So the grid is bisected:
    a scan of every step found the same threshold (docs/dev/experiments.md, 2026-12-22)."""
    grid = np.round(np.arange(CANDIDATE_SCORE, 1.0, THRESHOLD_STEP), 6)
    full = moderate_ap(gts, dets)
    low, high = 0, len(grid)                 # grid[low] keeps the AP; grid[high] (past the end) may not
    while high - low > 1:
        mid = (low + high) // 2
        low, high = (mid, high) if moderate_ap(gts, above(dets, grid[mid])) >= full - 1e-9 else (low, mid)
    return float(grid[low])


def seed_figures(val, test):
    """val, test: (ground truth, candidate detections) per frame. The threshold chosen on val and
    test's figures at it."""
    threshold = keeping_threshold(*val)
    gts, dets = test
    kept = above(dets, threshold)
    scored = evaluate_frames(gts, kept, "paper")
    r11, r40 = scored["r11"], scored["r40"]
    paper = r11["All"]["bev"]
    separation = score_separation(gts, dets)
    return {"threshold": threshold, "val_moderate": moderate_ap(val[0], above(val[1], threshold)),
            "easy": paper[0], "moderate": paper[1], "hard": paper[2], "moderate_candidates": moderate_ap(gts, dets),
            "moderate_r40": r40["All"]["bev"][1], "moderate_3d": r11["All"]["3d"][1],
            "moderate_3d_r40": r40["All"]["3d"][1],
            "interval": bootstrap_interval(gts, kept, 11), "interval_r40": bootstrap_interval(gts, kept, 40),
            "per_class": {c: r11[c]["bev"][1] for c in CLASSES},
            "per_class_r40": {c: r40[c]["bev"][1] for c in CLASSES}, "test_objects": class_counts(gts),
            "auroc": separation["auroc"], "matched_median_score": separation["matched_median_score"],
            "false_positive_median_score": separation["false_positive_median_score"],
            "boxes_per_frame": sum(map(len, kept)) / max(len(kept), 1)}


def summary(rows):
    """Mean and sample sd (n - 1) of every number of the seeds' rows, the per-class ones included."""
    def flat(row):
        return {**{k: v for k, v in row.items() if not k.startswith("per_class")},
                **{f"AP {c}": v for c, v in row["per_class"].items()},
                **{f"AP R40 {c}": v for c, v in row.get("per_class_r40", {}).items()}}
    table = [flat(r) for r in rows]
    keys = [k for k in table[0] if all(isinstance(t[k], (int, float)) for t in table)]
    values = {k: np.array([t[k] for t in table], dtype=np.float64) for k in keys}
    return {k: {"mean": float(v.mean()), "sd": float(v.std(ddof=1)) if len(v) > 1 else None,
                "min": float(v.min())} for k, v in values.items()}


def run(module, *args):
    """python -m MODULE ARGS; a failure stops the command with the step's name."""
    proc = subprocess.run([sys.executable, "-m", module, *map(str, args)])
    if proc.returncode:
        fail(f"{module} {' '.join(map(str, args))} exited with status {proc.returncode}")


def check_splits(root, splits):
    """Every split listed and labelled in `root` before the first seed trains (an hour on a CPU)."""
    import kitti
    for split in splits:
        data = kitti.Dataset(root)
        data.check_labelled(data.ids(split), f"split {split!r} of {root}, which every figure scores")


def measure_seed(args, seed):
    folder = Path(args.out) / f"seed{seed}"
    weights = folder / WEIGHTS_NAME
    run("voxelnet_keras.train", "--config", args.config, "--data-root", args.data_root, "--split", args.train_split,
        "--val-split", args.val_split, "--val-every", args.val_every, "--val-frames", args.val_frames,
        "--out", folder, "--seed", seed, "--precision", args.precision)
    labels = Path(args.data_root) / "training" / "label_2"
    loaded = {}
    inference = [] if args.inference_config is None else ["--config", args.inference_config]
    tag = "" if args.inference_config is None else "_" + Path(args.inference_config).stem
    for split in (args.val_split, args.test_split):
        predicted = folder / f"candidates_{split}{tag}"
        if not (predicted / "done").is_file():
            run("voxelnet_keras.predict", "--weights", weights, *inference, "--data-root", args.data_root,
                "--split", split, "--out", predicted, "--score-threshold", CANDIDATE_SCORE, "--precision", args.precision)
            (predicted / "done").touch()
        _, gts, dets = load_folders(labels, predicted, split)
        loaded[split] = (gts, dets)
    return {"seed": seed, **seed_figures(loaded[args.val_split], loaded[args.test_split])}


def format_row(name, row, fmt):
    return (f"{name:<6} {fmt(row['threshold'], 3):>9} {fmt(row['val_moderate'], 1):>7}  "
            f"{fmt(row['easy'], 1)} / {fmt(row['moderate'], 1)} / {fmt(row['hard'], 1)} {fmt(row['moderate_candidates'], 1):>6}  "
            + " ".join(f"{fmt(row['per_class'][c], 1):>6}" for c in ("Car", "Van", "Truck", "Pedestrian", "Cyclist"))
            + f"  {fmt(row['auroc'], 3):>6} {fmt(row['boxes_per_frame'], 1):>5}")


def main(argv=None):
    p = command_parser("python -m tools.seeds",
                       "Train a VoxelNet config under several seeds, choose each seed's score threshold on val "
                       "(the highest that keeps its moderate BEV AP) and score test at it: moderate BEV AP (R11, paper protocol), per class and "
                       "class-agnostic, and the AUROC; prints each seed and the mean +- sd, writes OUT/summary.json.",
                       "python -m tools.seeds --config demo --data-root data/synth --out runs/demo_seeds --seeds 0 1 2")
    p.add_argument("--config", default="demo", help="built-in config name or a JSON file")
    p.add_argument("--data-root", required=True, help="KITTI root with the train, val and test splits "
                                                       "(python -m kitti.synth --frames 450)")
    p.add_argument("--out", type=out_folder, required=True, help="folder of the seeds' runs (OUT/seed<N>/) and summary.json")
    p.add_argument("--seeds", type=random_seed, nargs="+", default=[0, 1, 2], help="training seeds")
    p.add_argument("--train-split", default="train")
    p.add_argument("--val-split", default="val", help="the split thresholds are chosen on")
    p.add_argument("--test-split", default="test", help="the split every figure comes from")
    p.add_argument("--inference-config", help="predict with this config's inference settings (box voting, "
                   "BatchNorm) on --config's trained weights: a recipe that differs from --config in inference only")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help="training and prediction precision (fp32 to compare seeds across CPUs; auto: kitti.hardware's rule)")
    p.add_argument("--val-every", type=positive_int, default=5, help="validate during training after every N-th epoch")
    p.add_argument("--val-frames", type=positive_int, default=30, help="frames of those validations (the last: all)")
    args = p.parse_args(argv)
    try:                   # the configs and splits checked before the first seed trains
        for config in filter(None, (args.config, args.inference_config)):
            load_config(config)
        check_splits(args.data_root, (args.train_split, args.val_split, args.test_split))
        rows = [measure_seed(args, seed) for seed in args.seeds]
    except (FileNotFoundError, ValueError) as err:
        fail(err)
    result = {"config": args.config, "inference_config": args.inference_config, "data_root": str(args.data_root),
              "seeds": rows, "summary": summary(rows)}
    name = "summary.json" if args.inference_config is None else f"summary_{Path(args.inference_config).stem}.json"
    write_text_atomic(Path(args.out) / name, json.dumps(result, indent=2))
    print("seed   threshold val mod  test easy / moderate / hard (all candidates)   Car    Van  Truck    Ped    Cyc"
          "   AUROC boxes")
    number = lambda v, digits: "-" if v is None else f"{v:.{digits}f}"
    for row in rows:
        print(format_row(str(row["seed"]), row, number))
    stats = result["summary"]
    mean_row = {k: stats[k]["mean"] for k in stats if not k.startswith("AP ")}
    mean_row["per_class"] = {c: stats[f"AP {c}"]["mean"] for c in CLASSES}
    print(format_row("mean", mean_row, number))
    sd_row = {k: stats[k]["sd"] for k in stats if not k.startswith("AP ")}
    sd_row["per_class"] = {c: stats[f"AP {c}"]["sd"] for c in CLASSES}
    print(format_row("sd", sd_row, number))
    print(f"lowest test moderate: {stats['moderate']['min']:.1f}; summary in {Path(args.out) / name}")
    print("seed   moderate BEV R11 [90% interval]  R40 [90% interval]   3D R11 / R40   per class R40: "
          "Car / Van / Truck / Ped / Cyc")
    for row in rows:
        print(f"{row['seed']:<6} {row['moderate']:5.1f} [{row['interval'][0]:.1f}, {row['interval'][1]:.1f}]"
              f"         {row['moderate_r40']:5.1f} [{row['interval_r40'][0]:.1f}, {row['interval_r40'][1]:.1f}]"
              f"   {row['moderate_3d']:5.1f} / {row['moderate_3d_r40']:5.1f}   "
              + " / ".join(f"{row['per_class_r40'][c]:.1f}" for c in CLASSES))
    counts = rows[0]["test_objects"]
    print("test objects (all / moderate): " + ", ".join(f"{c} {counts[c]['all']} / {counts[c]['moderate']}"
                                                         for c in CLASSES))
    return 0


if __name__ == "__main__":
    sys.exit(main())
