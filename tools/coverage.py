"""Where a recipe's boxes can come from, per class: the positives each labelled object gets from the
targets, on which anchor size, and how close the candidates a trained run proposed come to val's objects.

python -m tools.coverage --config ladder/3_anchors --data-root S --run R/seed0 [--train-frames 60]

Targets (the first --train-frames frames of the train split, as the frames are, unaugmented): per
object of each positive class that the detector is asked to find (not ignored, enough points), the
anchors `assign_targets` makes positive for it (a positive anchor counts for the box it overlaps most,
on the config's matching: rotated or nearest axis), split by the anchor size they sit on, and the
object's best matching IoU with any anchor. Candidates (RUN/candidates_val, every box tools.seeds kept
at score 0.05 or more): per class of val's labels, the share of objects some candidate overlaps at BEV
IoU 0.5 and at 0.7 and the median of each object's best overlap; and the scores' separation
(kitti.eval.score_separation: matched at the paper's IoU against false positives). Nothing is trained
or scored on test; the figures explain a rung, they do not rank it.
"""
import json
import sys
from pathlib import Path

import numpy as np

IOUS = (0.5, 0.7)


def positives_per_box(anchors, boxes, ignored, labels, config):
    """(G,) positives each box holds and (G, sizes) the same split by anchor size: every positive
    anchor counted once, for the non-ignored box it overlaps most on the config's matching; and (G,)
    each box's best matching IoU with any anchor."""
    from voxelnet_keras.anchors import anchor_sizes, anchors_per_cell
    from voxelnet_keras.targets import POSITIVE, anchor_box_pairs, first_per_anchor, nearest_axis
    matched = nearest_axis(boxes) if config["targets"]["iou"] == "nearest_axis" else boxes
    a, b, iou = anchor_box_pairs(anchors, matched)
    best = np.zeros(len(boxes))
    np.maximum.at(best, b, iou)
    keep = (labels[a] == POSITIVE) & ~ignored[b]
    a, b, iou = a[keep], b[keep], iou[keep]
    first = first_per_anchor(a, iou)                       # per anchor, the box it overlaps most
    yaws, sizes = len(config["anchor"]["yaws_deg"]), len(anchor_sizes(config))
    by_size = np.zeros((len(boxes), sizes), np.int64)
    np.add.at(by_size, (b[first], a[first] % anchors_per_cell(config) // yaws), 1)
    return by_size.sum(1), by_size, best


def target_coverage(source, ids):
    """{class: {"objects", "positives_median", "positives_mean", "one_or_none", "by_size", "best_iou_median"}}
    over the frames `ids` of a voxelnet_keras.data.FrameSource (its config's positive classes)."""
    from voxelnet_keras.data import kept_objects
    from voxelnet_keras.targets import assign_targets
    per = {}
    for frame_id in ids:
        points, boxes, ignored, members = source.frame(frame_id)
        labels, _ = assign_targets(source.anchors, boxes, ignored, source.config)
        count, by_size, best = positives_per_box(source.anchors, boxes, ignored, labels, source.config)
        for g, o in enumerate(kept_objects(source.objects(frame_id), source.config)):
            if not ignored[g]:
                per.setdefault(o.type, []).append((count[g], by_size[g], best[g]))
    table = {}
    for name, rows in per.items():
        count = np.array([r[0] for r in rows])
        table[name] = {"objects": len(rows), "positives_median": float(np.median(count)),
                       "positives_mean": float(count.mean()), "one_or_none": float(np.mean(count <= 1)),
                       "by_size": np.sum([r[1] for r in rows], 0).tolist(),
                       "best_iou_median": float(np.median([r[2] for r in rows]))}
    return table


def candidate_reach(gts, dets, classes):
    """{class: {"objects", "reached_0.5", "reached_0.7", "best_iou_median"}}: of the labelled objects of
    each class (every difficulty), the share some candidate overlaps at BEV IoU 0.5 and 0.7 or more."""
    import kitti
    from kitti.geometry import camera_bev_rects
    best = {c: [] for c in classes}
    for frame_gts, frame_dets in zip(gts, dets):
        objects = [o for o in frame_gts if o.type in best]
        if not objects:
            continue
        rects = (camera_bev_rects(np.array([o.box3d for o in group]).reshape(-1, 7)) for group in (objects, frame_dets))
        overlap = kitti.bev_iou(*rects) if frame_dets else np.zeros((len(objects), 1))
        for o, reach in zip(objects, overlap.max(1)):
            best[o.type].append(reach)
    return {c: {"objects": len(v), **{f"reached_{t}": float(np.mean(np.array(v) >= t)) if v else None for t in IOUS},
                "best_iou_median": float(np.median(v)) if v else None} for c, v in best.items()}


def main(argv=None):
    from kitti.cli import command_parser, fail, out_folder, positive_int
    p = command_parser("python -m tools.coverage",
                       "Per class: the positives the targets give each labelled object (by anchor size) on train "
                       "frames, and how close a run's val candidates come to val's objects (BEV IoU 0.5, 0.7).",
                       "python -m tools.coverage --config ladder/3_anchors --data-root S --run R/seed0")
    p.add_argument("--config", required=True, help="the run's config (a name under voxelnet_keras/configs or a path)")
    p.add_argument("--data-root", required=True, help="KITTI-layout root the run trained on")
    p.add_argument("--run", required=True, help="a tools.seeds seed folder holding candidates_val/")
    p.add_argument("--train-split", default="train")
    p.add_argument("--val-split", default="val")
    p.add_argument("--train-frames", type=positive_int, default=60, help="how many train frames the targets are counted on")
    p.add_argument("--out", type=out_folder, help="also write OUT/coverage.json")
    args = p.parse_args(argv)
    import kitti
    from kitti.eval import PAPER, load_folders, score_separation
    from kitti.io import write_text_atomic
    from voxelnet_keras.anchors import anchor_sizes
    from voxelnet_keras.config import load_config
    from voxelnet_keras.data import FrameSource
    try:
        config = load_config(args.config)
        source = FrameSource(args.data_root, config)
        train_ids = source.data.ids(args.train_split)[:args.train_frames]
        _, gts, dets = load_folders(Path(args.data_root) / "training" / "label_2", Path(args.run) / "candidates_val",
                                    args.val_split)
    except (FileNotFoundError, ValueError, kitti.KittiFormatError) as err:
        fail(err)
    targets, reach = target_coverage(source, train_ids), candidate_reach(gts, dets, tuple(PAPER))
    separation = score_separation(gts, dets)
    sizes = " / ".join(f"{l:g} x {w:g}" for l, w, _, _ in anchor_sizes(config))
    print(f"targets on {len(train_ids)} {args.train_split} frames ({config['targets']['iou']} matching; "
          f"anchor sizes {sizes} m)")
    print("class        objects  positives median / mean  one or none  best IoU median  positives by anchor size")
    for name, t in targets.items():
        print(f"{name:<12} {t['objects']:>7} {t['positives_median']:>12.0f} / {t['positives_mean']:<6.1f}"
              f" {100 * t['one_or_none']:>10.0f}% {t['best_iou_median']:>16.2f}  {' / '.join(map(str, t['by_size']))}")
    print(f"\nval candidates of {args.run} ({len(gts)} frames)")
    print("class        objects  reached at 0.5  at 0.7  best IoU median")
    for name, r in reach.items():
        if r["objects"]:
            print(f"{name:<12} {r['objects']:>7} {100 * r['reached_0.5']:>14.0f}% {100 * r['reached_0.7']:>6.0f}%"
                  f" {r['best_iou_median']:>16.2f}")
    print(f"matched candidates {separation['matched']} (median score {separation['matched_median_score']}), "
          f"false {separation['false_positives']} (median {separation['false_positive_median_score']}), "
          f"AUROC {separation['auroc']}")
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        write_text_atomic(Path(args.out) / "coverage.json", json.dumps(
            {"config": args.config, "run": str(args.run), "train_frames": len(train_ids), "targets": targets,
             "candidates": reach, "separation": separation}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
