"""LiDAR + camera late fusion (paper abstract, 1.5): VoxelNet finds 3D boxes in the point cloud,
each box is projected through the KITTI calibration into image_2, and the ResNet names the crop.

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
import time
import warnings
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
warnings.filterwarnings("ignore", category=FutureWarning)      # torch.jit notices at fastai's import

import numpy as np

import kitti
from kitti.drawing import draw_bev, draw_image
from kitti.geometry import crop_box, projected_box2d
from kitti.cli import PRECISION_AUTO, command_parser, out_folder, positive_float, positive_int, probability, shard, take_shard
from kitti.io import save_figure_atomic, write_text_atomic
from kitti.runs import ResultLog, file_stamp
from tools.demo import CACHE as DEMO_CACHE, prepare_demo
from voxelnet_keras.config import PRECISIONS, load_config, weights_config
from voxelnet_keras.predict import STAGES as DETECTOR_STAGES

REPO = Path(__file__).resolve().parent
DEFAULT_VOXELNET = Path("runs/voxelnet/voxelnet.weights.h5")
DEFAULT_CLASSIFIER = Path("runs/classifier/classifier.pth")
DEMO_FRAME = "000123"        # what --demo shows without --frame
DARKNESS = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0)    # the low-light study's gammas
DEFAULT_SCORE = "product"    # measured against "detector" on the sample frames and synthetic val (docs/deviations.md)
MIN_CROP_PIXELS = 8          # a projected box narrower or lower than this is too small to classify
STAGES = (*DETECTOR_STAGES, "project", "classify")


class UserError(Exception):
    """Bad input: reported as one line on stderr, exit status 2."""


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
    p.add_argument("--voxelnet-weights", default=str(DEFAULT_VOXELNET), help="VoxelNet .weights.h5")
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
                        "run trains both on the CPU: 10-15 minutes on 2 cores (AMX Xeon, AMD EPYC), up to 40 on older ones; later runs take seconds); "
                        f"shows frame {DEMO_FRAME} unless --frame or --split says otherwise")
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


def darken(image, gamma):
    """Low light: intensities to the power gamma (gamma > 1 is darker)."""
    if gamma == 1.0:
        return image
    return (255.0 * (image.astype(np.float32) / 255.0) ** gamma).astype(np.uint8)


class Fusion:
    """The two trained networks and the projection between them."""

    def __init__(self, voxelnet_weights, classifier_weights, config=None, precision="fp32", device="auto"):
        voxelnet_weights, classifier_weights = Path(voxelnet_weights), Path(classifier_weights)
        if not voxelnet_weights.is_file():
            raise UserError(f"VoxelNet weights {voxelnet_weights} not found: train them with "
                            "`python -m voxelnet_keras.train --out runs/voxelnet ...`, pass --voxelnet-weights, "
                            "or try `python fusion.py --demo --frame 000123`")
        classifier_file = classifier_weights / "classifier.pth" if classifier_weights.is_dir() else classifier_weights
        if not classifier_file.is_file():
            raise UserError(f"classifier weights {classifier_file} not found: train them with "
                            "`python -m resnet_fastai.train --out runs/classifier ...`, pass --classifier-weights, "
                            "or try `python fusion.py --demo --frame 000123`")
        self.config = load_config(config or weights_config(voxelnet_weights))
        share_gpu()
        from voxelnet_keras.predict import Detector
        from resnet_fastai import Classifier
        try:
            self.detector = Detector(self.config, voxelnet_weights, precision)
            self.classifier = Classifier.load(classifier_file, device=device, precision=precision)
            self.precision = "+".join(dict.fromkeys((self.detector.precision, self.classifier.precision)))
        except (FileNotFoundError, ValueError) as err:
            raise UserError(str(err)) from None

    def run(self, data, frame_id, score_threshold=None, gamma=1.0):
        """One frame of a kitti.Dataset, read and fused (`fuse`)."""
        from kitti.io import finite_points
        t = time.perf_counter()
        points, image = finite_points(data.velodyne(frame_id), f"frame {frame_id}"), data.image(frame_id)
        calib = data.calib(frame_id)
        return self.fuse(points, image, calib, score_threshold, gamma, {"load": time.perf_counter() - t})

    def fuse(self, points, image, calib, score_threshold=None, gamma=1.0, timing=None):
        """A Velodyne cloud (N, 4), its RGB image and kitti.Calibration, in memory, through both networks:
        the detector's boxes in the camera's view, projected once, and a class for each one the image
        (darkened by `gamma`) shows large enough."""
        timing = {"load": 0.0} if timing is None else timing
        detections, points = self.detector.detect_cloud(points, calib, image.shape[:2], score_threshold, timing)
        t = time.perf_counter()
        image = darken(image, gamma)
        crops, where = crops_to_classify(detections, image)
        timing["project"] = time.perf_counter() - t
        t = time.perf_counter()
        probabilities = [None] * len(detections)
        if crops:
            _, probs = self.classifier.predict(crops)
            for k, crop in enumerate(where):
                if isinstance(crop, int):
                    probabilities[k] = dict(zip(self.classifier.classes, map(float, probs[crop])))
        timing["classify"] = time.perf_counter() - t
        return FusedFrame(detections, probabilities, [None if isinstance(w, int) else w for w in where], image,
                          points, timing)


def crops_to_classify(detections, image):
    """The image crops the classifier will see, and for each box the index of its crop or why it
    has none."""
    crops, where = [], []
    for inside, box2d in zip(detections.in_image, detections.box2d):
        crop = crop_box(image, box2d) if inside else None
        if not inside:
            where.append("outside the image")
        elif crop is None or min(crop.shape[:2]) < MIN_CROP_PIXELS:
            where.append(f"too small to classify ({'0x0' if crop is None else f'{crop.shape[1]}x{crop.shape[0]}'} px)")
        else:
            where.append(len(crops))
            crops.append(crop)
    return crops, where


@dataclasses.dataclass(frozen=True)
class FusedFrame:
    """One frame fused: the detector's boxes, each box's class probabilities (None where it was not
    classified, and then the reason), the image and the FOV points the pictures draw, the time of
    each stage."""
    detections: kitti.Detections
    probabilities: list          # per box: {class: p} or None
    unclassified_reasons: list   # per box: None, or why it has no class
    image: np.ndarray
    points: np.ndarray
    timing: dict

    def classes(self):
        return [max(p, key=p.get) if p else None for p in self.probabilities]

    def scores(self, rule=DEFAULT_SCORE):
        """The results' score: the VoxelNet score ("detector"), or its product with the class
        probability ("product"; an unclassified box keeps the detector's score)."""
        probability = np.array([max(p.values()) if p and rule == "product" else 1.0 for p in self.probabilities])
        return self.detections.score * probability

    def objects(self, score=DEFAULT_SCORE):
        """KITTI result lines: every box in the image; an unclassified one keeps type Object."""
        return self.detections.objects([c or "Object" for c in self.classes()], self.scores(score))

    def records(self):
        """Per box, what the frame's JSON holds and the pictures draw."""
        d, inside = self.detections, self.detections.in_image
        return [{"lidar_box": d.lidar[k].tolist(), "camera_box": d.camera[k].tolist(), "alpha": float(d.alpha[k]),
                 "voxelnet_score": float(d.score[k]), "box2d": d.box2d[k].tolist() if inside[k] else None,
                 "class": c, "probability": None if p is None else max(p.values()), "class_probabilities": p,
                 "unclassified_reason": r}
                for k, (c, p, r) in enumerate(zip(self.classes(), self.probabilities, self.unclassified_reasons))]


def share_gpu():
    """TensorFlow takes GPU memory as it needs it, so torch can run beside it."""
    from voxelnet_keras.backend import tf
    for gpu in tf.config.list_physical_devices("GPU"):
        tf.config.experimental.set_memory_growth(gpu, True)


def print_table(frame_id, detections, timing):
    print(f"frame {frame_id}: {len(detections)} detection(s)" + ("" if detections else " - nothing found, "
                                                                 "empty outputs written"))
    if detections:
        print(f"  {'class':<11} {'prob':>5} {'score':>6} {'x':>7} {'y':>7} {'z':>6}  2D box / note")
    for d in detections:
        x, y, z = d["lidar_box"][:3]
        note = " ".join(f"{v:.0f}" for v in d["box2d"]) if d["box2d"] else ""
        if d["unclassified_reason"]:
            note += f" ({d['unclassified_reason']})"
        prob = f"{d['probability']:.2f}" if d["probability"] is not None else "-"
        print(f"  {d['class'] or '-':<11} {prob:>5} {d['voxelnet_score']:6.3f} {x:7.2f} {y:7.2f} {z:6.2f}  {note}")
    print("  ms: " + ", ".join(f"{s} {1000 * timing.get(s, 0):.1f}" for s in STAGES) +
          f", total {1000 * sum(timing.get(s, 0) for s in STAGES):.1f}")


@dataclasses.dataclass(frozen=True)
class FrameOptions:
    """What the frame loop takes of the command line."""
    score_threshold: float | None = None     # VoxelNet's; None: the config's
    darken: float = 1.0                      # camera gamma before classification
    score: str = DEFAULT_SCORE               # the results' score rule (FusedFrame.scores)
    show_gt: bool = False                    # draw the labels too


def fuse_frame(fusion, data, frame_id, out, options, quiet=False):
    """One frame fused into OUT: its KITTI results, its JSON, and (unless quiet) the two pictures and
    the table. Returns the FusedFrame."""
    fused = fusion.run(data, frame_id, options.score_threshold, options.darken)
    records = fused.records()
    kitti.write_labels(out / f"{frame_id}.txt", fused.objects(options.score))
    write_text_atomic(out / f"{frame_id}.json", json.dumps({"frame": frame_id, "darken": options.darken,
                                                            "detections": records}, indent=2))
    if not quiet:
        calib = data.calib(frame_id)
        truth = data.labels(frame_id) if options.show_gt and data.has_labels(frame_id) else ()
        draw_image(fused.image, records, calib, out / f"{frame_id}.png", truth)
        draw_bev(fused.points, records, fusion.config, out / f"{frame_id}_bev.png", calib, fused.image.shape, truth)
        print_table(frame_id, records, fused.timing)
    return fused


def ground_truth_accuracy(fusion, data, ids, gamma=1.0, boxes="labels"):
    """The classifier alone on the labelled objects of its classes, darkened by gamma: cropped by
    their labelled 2D boxes (what it was trained on) or by their projected 3D boxes (what it sees
    at fusion time, from VoxelNet)."""
    crops, truth = [], []
    for frame in ids:
        image = darken(data.image(frame), gamma)
        calib = data.calib(frame)
        for o in data.labels(frame):
            if o.type in fusion.classifier.classes:
                box = o.box2d if boxes == "labels" else projected_box2d(o, calib, image.shape)
                crop = crop_box(image, box)
                if crop is not None and min(crop.shape[:2]) >= MIN_CROP_PIXELS:
                    crops.append(crop)
                    truth.append(o.type)
    names, _ = fusion.classifier.predict(crops)
    return float(np.mean([a == b for a, b in zip(names, truth)])) if truth else float("nan")


def evaluate_split(data, ids, out):
    from kitti.eval import class_recall, evaluate_frames
    gts = [data.labels(i) for i in ids]
    dets = [kitti.read_labels(out / f"{i}.txt", need_score=True) for i in ids]
    return {"official": evaluate_frames(gts, dets, "official"), "paper": evaluate_frames(gts, dets, "paper"),
            "class_recall_moderate": class_recall(gts, dets)}


def low_light_study(fusion, data, ids, out, options):
    """`--low-light-study`: the split fused at each darkness into OUT/darken_<gamma>; the classifier's
    accuracy on the labelled and on the projected boxes, and the fused and LiDAR AP, against darkness,
    with the LiDAR detections unchanged (paper 1.5: "even in low-light situations, the LiDAR would still
    be able to perform object detection")."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = []
    for gamma in DARKNESS:
        sub = out / f"darken_{gamma:g}"
        sub.mkdir(parents=True, exist_ok=True)
        dark = dataclasses.replace(options, darken=gamma)
        boxes = [fuse_frame(fusion, data, frame, sub, dark, quiet=True).detections.lidar.tolist() for frame in ids]
        scores = evaluate_split(data, ids, sub)
        rows.append({"gamma": gamma, "classification_accuracy": ground_truth_accuracy(fusion, data, ids, gamma),
                     "classification_accuracy_projected": ground_truth_accuracy(fusion, data, ids, gamma, "projected"),
                     "fused_ap_moderate": float(np.mean([scores["official"]["r40"][c]["bbox"][1]
                                                         for c in ("Car", "Pedestrian", "Cyclist")])),
                     "lidar_ap_moderate": scores["paper"]["r40"]["All"]["bev"][1],
                     "lidar_boxes": boxes})
    unchanged = all(r["lidar_boxes"] == rows[0]["lidar_boxes"] for r in rows)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    g = [r["gamma"] for r in rows]
    ax.plot(g, [r["classification_accuracy"] for r in rows], "o-", label="classifier accuracy (GT boxes)")
    ax.plot(g, [r["fused_ap_moderate"] / 100 for r in rows], "s-", label="fused AP, moderate (official, mean)")
    ax.plot(g, [r["lidar_ap_moderate"] / 100 for r in rows], "^--", label="LiDAR AP, moderate (paper protocol)")
    ax.set_xlabel("darkness gamma (pixel ** gamma)"), ax.set_ylim(0, 1.05), ax.legend(fontsize=8)
    ax.set_title("Low light: the camera fades, the LiDAR does not")
    save_figure_atomic(fig, out / "low_light.png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    summary = {"rows": [{k: v for k, v in r.items() if k != "lidar_boxes"} for r in rows],
               "lidar_detections_unchanged": unchanged}
    write_text_atomic(out / "low_light.json", json.dumps(summary, indent=2))
    for r in summary["rows"]:
        print(f"gamma {r['gamma']:>4}: accuracy {r['classification_accuracy']:.3f} (projected boxes "
              f"{r['classification_accuracy_projected']:.3f}), fused AP {r['fused_ap_moderate']:.2f}, "
              f"LiDAR AP {r['lidar_ap_moderate']:.2f}")
    print(f"LiDAR detections unchanged across darkness: {unchanged}")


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
        if ids:             # a missing or malformed frame is reported before the models load
            data.check_frame(ids[0], labels=data.has_labels(ids[0]))
        fusion = Fusion(args.voxelnet_weights, args.classifier_weights, args.voxelnet_config, args.precision, args.device)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        options = FrameOptions(args.score_threshold, args.darken, args.score, args.show_gt)
        if args.low_light_study:
            return low_light_study(fusion, data, ids, out, options) or 0
        runs, todo, log = [], ids, None
        if args.split:          # a rerun with the same --out and settings does no frame twice
            log = ResultLog(out, {"command": "fusion", "voxelnet": file_stamp(args.voxelnet_weights),
                                  "classifier": file_stamp(args.classifier_weights), "config": fusion.config,
                                  "data_root": str(Path(args.data_root).resolve()), "part": data.part.name,
                                  "options": dataclasses.asdict(options), "precision": fusion.precision})
            todo = log.todo(ids)
        iterator = todo
        if len(todo) > 1:
            from tqdm import tqdm
            iterator = tqdm(todo, desc="fusion", unit="frame")
        for frame in iterator:
            for _ in range(args.repeats):
                runs.append(fuse_frame(fusion, data, frame, out, options, quiet=len(ids) > 1).timing)
            if log:
                log.finished(frame)
        if args.eval and args.split:
            scores = evaluate_split(data, ids, out)
            scores["classifier_accuracy"] = {b: ground_truth_accuracy(fusion, data, ids, boxes=b)
                                             for b in ("labels", "projected")}
            write_text_atomic(out / "eval.json", json.dumps(scores, indent=2))
            from kitti.eval import format_class_recall, format_table
            print(format_table(scores["official"]))
            print(format_table(scores["paper"]))
            print(format_class_recall(scores["class_recall_moderate"]))
            print("classifier accuracy on the labelled objects, cropped by their label boxes {labels:.3f}, by their "
                  "projected 3D boxes {projected:.3f}".format(**scores["classifier_accuracy"]))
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
