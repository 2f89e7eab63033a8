"""LiDAR + camera late fusion (paper abstract, 1.5): VoxelNet finds 3D boxes in the point cloud,
each box is projected through the KITTI calibration into image_2, and the ResNet names the crop.
The command: its arguments, the frame loop and the exit status; what it runs is `late_fusion`.

    python fusion.py --frame 000123 [--data-root data/kitti] [--voxelnet-weights W]
        [--classifier-weights C] [--out outputs] [--score-threshold X] [--precision auto|fp32|bf16|fp16]
    python fusion.py --split val --eval          # a whole split, scored with kitti.eval
    python fusion.py --demo                      # no KITTI, no weights: synthetic data, small models
    python fusion.py --split val --low-light-study

Exit status 2 with one line on stderr for bad input (missing weights, data root, frame, file).
"""
import dataclasses
import json
import os
import sys
import warnings
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
warnings.filterwarnings("ignore", category=FutureWarning)      # torch.jit notices at fastai's import

import numpy as np

import kitti
from kitti.cli import PRECISION_AUTO, command_parser, out_folder, positive_float, positive_int, probability, shard, take_shard
from kitti.io import write_text_atomic
from kitti.runs import ResultLog, file_stamp
from late_fusion import DEFAULT_SCORE, STAGES, Fusion, UserError
from late_fusion.evaluation import classifier_accuracy, evaluate_split, label_classes, print_scores
from late_fusion.low_light import low_light_study
from late_fusion.outputs import FrameOptions, write_fused
from tools.demo import CACHE as DEMO_CACHE, prepare_demo
from voxelnet_keras.config import PRECISIONS

REPO = Path(__file__).resolve().parent
DEFAULT_VOXELNET = Path("runs/voxelnet/voxelnet.weights.h5")
DEFAULT_CLASSIFIER = Path("runs/classifier/classifier.pth")
DEMO_FRAME = "000123"        # what --demo shows without --frame


def parse_args(argv=None):
    p = command_parser("python fusion.py",
                       "Late fusion of LiDAR and camera on KITTI: VoxelNet finds class-agnostic 3D boxes in the "
                       "Velodyne cloud, each box is projected into image_2 through the calibration, and the "
                       "ResNet classifier names its crop. Writes the KITTI results, two pictures and a JSON "
                       "per frame.",
                       "python fusion.py --frame 000123        (or, with no KITTI and no weights: python fusion.py --demo)")
    p.add_argument("--frame", help="six-digit KITTI frame id, e.g. 000123")
    p.add_argument("--split", help="run every frame of ImageSets/<split>.txt (or a file of ids)")
    p.add_argument("--shard", type=shard, metavar="I/N",
                   help="with --split: only every N-th frame from the I-th (N processes fill one --out)")
    p.add_argument("--data-root", default="data/kitti", help="KITTI root holding training/ and ImageSets/")
    p.add_argument("--voxelnet-weights", default=str(DEFAULT_VOXELNET), help="VoxelNet .weights.h5 or its run folder")
    p.add_argument("--voxelnet-config", help="config name or path (default: config.json beside the weights, else paper)")
    p.add_argument("--classifier-weights", default=str(DEFAULT_CLASSIFIER),
                   help="classifier.pth (classifier.json beside it) or its run folder")
    p.add_argument("--out", type=out_folder, default="outputs", help="folder for the results, pictures and JSON")
    p.add_argument("--show-gt", action="store_true", help="draw the frame's labels (magenta) beside the detections")
    p.add_argument("--score-threshold", type=probability, help="VoxelNet score threshold (default: the config's)")
    p.add_argument("--score", choices=["detector", "product"], default=DEFAULT_SCORE,
                   help="the results' score: VoxelNet's, or VoxelNet's times the class probability")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help=f"compute precision of both networks; {PRECISION_AUTO}")
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                   help="where the classifier runs: auto picks CUDA when torch sees a GPU")
    p.add_argument("--darken", type=positive_float, default=1.0, metavar="GAMMA",
                   help="darken the camera image (pixel^GAMMA) before classification; 1 = unchanged")
    p.add_argument("--eval", action="store_true", help="with --split: score the fused results (OUT/eval.json)")
    p.add_argument("--low-light-study", action="store_true", help="with --split: accuracy and AP against darkness")
    p.add_argument("--demo", action="store_true",
                   help=f"synthetic KITTI and two small models, made on first use and cached in {DEMO_CACHE.relative_to(REPO)} (the first "
                        f"run trains both: 5-35 minutes on 2 CPU cores, by the CPU; then seconds); shows frame {DEMO_FRAME} unless --frame or --split says otherwise")
    p.add_argument("--demo-cache", metavar="DIR", type=out_folder,
                   help=f"where --demo keeps its data and models (default: {DEMO_CACHE.relative_to(REPO)} in the clone; "
                        "on Colab a Drive folder keeps them)")
    p.add_argument("--repeats", type=positive_int, default=1, help="run the frame N times (timing)")
    p.add_argument("--timing-json", help="write median ms per stage (after warm-up) here")
    args = p.parse_args(argv)
    if args.demo and not (args.frame or args.split):
        args.frame = DEMO_FRAME
    if bool(args.frame) == bool(args.split):
        p.error("give either --frame ID or --split NAME")
    if (args.eval or args.low_light_study) and not args.split:
        p.error("--eval and --low-light-study score a split: give --split NAME")
    if args.shard and (not args.split or args.eval or args.low_light_study):
        p.error("--shard takes a share of a --split; score the filled folder once with kitti.eval")
    return args


def main(argv=None):
    args = parse_args(argv)
    try:
        if args.frame:
            kitti.check_frame_id(args.frame)
        if args.demo:
            paths = prepare_demo(args.demo_cache or DEMO_CACHE)
            args.data_root, args.voxelnet_weights, args.classifier_weights = (
                str(paths["data_root"]), str(paths["voxelnet"]), str(paths["classifier"]))
        try:
            data = kitti.Dataset.for_split(args.data_root, args.split)
        except FileNotFoundError as err:
            raise UserError(f"{err}; get KITTI's object data into it, or run `python fusion.py --demo --frame 000123`") from None
        ids = data.ids(args.split) if args.split else [args.frame]
        ids = take_shard(ids, args.shard) if args.shard else ids
        if ids:             # a missing or malformed frame, or the labels a score needs, said before the models load
            data.check_frame(ids[0], labels=data.has_labels(ids[0]))
            if args.eval or args.low_light_study:
                data.check_labelled(ids, f"--split {args.split}, scored against its labels")
        fusion = Fusion(args.voxelnet_weights, args.classifier_weights, args.voxelnet_config, args.precision, args.device)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        options = FrameOptions(args.score_threshold, args.darken, args.score, args.show_gt, args.eval)
        if args.low_light_study:
            return low_light_study(fusion, data, ids, out, options) or 0
        runs, todo, log = [], ids, None
        if args.split:          # a rerun with the same --out and settings does no frame twice
            log = ResultLog(out, {"command": "fusion", **{k: file_stamp(f) for k, f in fusion.weights.items()},
                                  "config": fusion.config,
                                  "data_root": str(Path(args.data_root).resolve()), "part": data.part.name,
                                  "options": dataclasses.asdict(options), "precision": fusion.precision})
            todo = log.todo(ids)
        iterator = todo
        if len(todo) > 1:
            from tqdm import tqdm
            iterator = tqdm(todo, desc="fusion", unit="frame")
        labels = args.show_gt or args.eval
        for frame in iterator:
            for _ in range(args.repeats):
                fused = fusion.run(data, frame, args.score_threshold, args.darken, labels)
                labelled = label_classes(fusion.classifier, fused) if args.eval else None
                write_fused(fused, out, fusion.config, options, quiet=len(ids) > 1, labelled=labelled)
                runs.append(fused.timing)
            if log:
                log.finished(frame)
        if args.eval:
            scores = {**evaluate_split(data, ids, out), "classifier_accuracy": classifier_accuracy(out, ids)}
            write_text_atomic(out / "eval.json", json.dumps(scores, indent=2))
            print_scores(scores)
        if args.timing_json and runs:
            warm = runs[1:] if len(runs) > 1 else runs
            ms = {s: 1000 * float(np.median([t.get(s, 0) for t in warm])) for s in STAGES}
            ms["total"] = float(sum(ms.values()))
            write_text_atomic(args.timing_json, json.dumps({"command": "fusion", "precision": fusion.precision,
                                                            "ms": ms, "runs": len(warm)}, indent=2))
        print(f"outputs in {out}/")
        return 0
    except (UserError, ValueError, FileNotFoundError) as err:   # KittiFormatError is a ValueError
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
