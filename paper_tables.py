"""Rerun the paper's tables from a VoxelNet run and a classifier run.

    python paper_tables.py --voxelnet-run RUN --classifier-run RUN --data-root R --split S --out DIR

Evaluates what is not yet evaluated (VoxelNet predictions, the fusion), then writes
DIR/tables.md and DIR/tables.json: Table 3.1 (VoxelNet AP, paper protocol, and inference ms),
Tables 3.2 and 3.3 (classifier after stage 1 and 2), Table 3.4 (per-class accuracy), each as
{"paper": ..., "ours": ...}, the fused AP, and the run's figures copied beside.
"""
import dataclasses
import hashlib
import json
import os
import platform
import shutil
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
warnings.filterwarnings("ignore", category=FutureWarning)      # torch.jit notices at fastai's import

import numpy as np

from tqdm import tqdm

import kitti
from kitti.cli import command_parser, out_folder
from kitti.eval import format_class_recall
from kitti.frame import read_frame
from kitti.io import read_csv, write_text_atomic
from late_fusion import Fusion, UserError
from resnet_fastai.inference import WEIGHTS_NAME as CLASSIFIER_FILE
from voxelnet_keras.runio import WEIGHTS_NAME as VOXELNET_FILE

PAPER = {
    "table_3_1": {"easy": 75.52, "moderate": 54.73, "hard": 53.92, "inference_ms": 253},
    "table_3_2": {"train_loss": .3259, "valid_loss": .2580, "accuracy": .9170, "precision": .9197, "recall": .9174,
                  "f1": .9167},
    "table_3_3": {"train_loss": .2238, "valid_loss": .2262, "accuracy": .9360, "precision": .9362, "recall": .9364,
                  "f1": .9357},
    "table_3_4": {"Car": .9505, "Pedestrian": .9560, "Cyclist": .9223, "Truck": .9760, "Van": .8514},
}
FIGURES = {"voxelnet": ["loss.png"],
           "classifier": ["lr_find_stage1.png", "lr_find_stage2.png", "loss_stage1.png", "loss_stage2.png",
                          "schedule_stage1.png", "schedule_stage2.png", "confusion_matrix.png"]}
CLASSIFIER_KEYS = ("train_loss", "valid_loss", "accuracy", "precision", "recall", "f1")


def weights_key(*paths):
    """The cache folder's name: a hash of the weights' bytes, so new weights never meet old results."""
    digest = hashlib.sha256()
    for path in paths:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()[:12]


def frames_to_do(ids, *folders):
    """The frames of `ids` without a result file yet in one of `folders`: an interrupted run
    continues where it was."""
    return [i for i in ids if not all((folder / f"{i}.txt").is_file() for folder in folders)]


def unfinished(voxelnet_run, classifier_run):
    """What each run has not finished of what it was asked, as sentences (empty: both finished)."""
    missing = []
    record = json.loads((voxelnet_run / "run.json").read_text()) if (voxelnet_run / "run.json").is_file() else {}
    rows = read_csv(voxelnet_run / "history.csv")
    planned, done = record.get("epochs"), int(rows[-1]["epoch"]) if rows else 0
    if planned is None or done < planned:
        missing.append(f"the VoxelNet run {voxelnet_run} has {done} of {planned or 'its'} epochs")
    metrics = json.loads((classifier_run / "metrics.json").read_text())
    missing += [f"the classifier run {classifier_run} has not finished {s}" for s in ("stage1", "stage2")
                if s not in metrics]
    return missing


def predict_split(fusion, data, todo, lidar, fused):
    """Each frame of `todo` read and detected once: VoxelNet's class-agnostic boxes to `lidar`
    (Table 3.1) and, where `fused` lacks the frame, the classes of the same boxes to `fused`.
    Returns the seconds each frame took to read and detect, the first (which traces the network) left out."""
    totals = []
    for frame_id in tqdm(todo, desc="VoxelNet and fusion", unit="frame"):
        timing = {}
        frame = read_frame(data, frame_id, timing=timing)
        detections = fusion.detector.detect(frame, timing=timing)
        totals.append(sum(timing.values()))
        kitti.write_labels(lidar / f"{frame_id}.txt", detections.objects())
        if not (fused / f"{frame_id}.txt").is_file():
            seen = fusion.classify(dataclasses.replace(frame, image=data.image(frame_id)), detections)
            kitti.write_labels(fused / f"{frame_id}.txt", seen.objects())
    return totals[1:] or totals


def results(voxelnet_run, classifier_run, data, ids, out, device="auto"):
    """The folders of VoxelNet's and the fused results for these weights (hashes of their bytes, so
    new weights never meet old results), the frames of `ids` missing from either predicted first."""
    voxelnet, classifier = voxelnet_run / VOXELNET_FILE, classifier_run / CLASSIFIER_FILE
    lidar = out / "voxelnet_results" / weights_key(voxelnet)
    fused = out / "fused_results" / weights_key(voxelnet, classifier)
    todo = frames_to_do(ids, lidar, fused)
    if todo:
        fusion = Fusion(voxelnet, classifier, device=device)          # the run's config.json, beside the weights
        seconds = predict_split(fusion, data, todo, lidar, fused)
        timing = lidar / "timing.json"             # the median of the pass that timed the most frames
        if len(seconds) >= (json.loads(timing.read_text()).get("frames", 0) if timing.is_file() else 0):
            write_text_atomic(timing, json.dumps({"ms": 1000 * float(np.median(seconds)), "frames": len(seconds)}))
    return lidar, fused


def voxelnet_table(data, ids, lidar):
    """Table 3.1: VoxelNet's results scored with the paper's protocol (BEV, R11 as the VoxelNet code of the
    paper's time scored, R40 beside it), and its inference time."""
    from kitti.eval import evaluate_frames
    scores = evaluate_frames([data.labels(i) for i in ids],
                             [kitti.read_labels(lidar / f"{i}.txt", need_score=True) for i in ids], "paper")
    easy, moderate, hard = scores["r11"]["All"]["bev"]
    ms = json.loads((lidar / "timing.json").read_text())["ms"] if (lidar / "timing.json").is_file() else None
    return {"easy": easy, "moderate": moderate, "hard": hard, "inference_ms": ms, "r40": scores["r40"]["All"]["bev"]}


def classifier_tables(run):
    """Tables 3.2-3.4 from the run's metrics (a stage not finished gives empty cells, --partial)."""
    metrics = json.loads((run / "metrics.json").read_text())
    stage = lambda s: {k: metrics[s][k] for k in CLASSIFIER_KEYS} if s in metrics else {}
    last = metrics.get("stage2", {})
    per_class = last.get("per_class_accuracy", {})
    return stage("stage1"), stage("stage2"), {c: per_class.get(c) for c in PAPER["table_3_4"]}, \
        last.get("inference_ms_per_image")


def fused_ap(data, ids, fused):
    """The fused results scored: official per class and paper protocol."""
    from late_fusion.evaluation import evaluate_split
    scores = evaluate_split(data, ids, fused)
    return {"official_r40_moderate": {c: scores["official"]["r40"][c]["3d"][1] for c in ("Car", "Pedestrian", "Cyclist")},
            "official_r40_moderate_bbox": {c: scores["official"]["r40"][c]["bbox"][1]
                                           for c in ("Car", "Pedestrian", "Cyclist")},
            "paper_r40_bev": scores["paper"]["r40"]["All"]["bev"],
            "class_recall_moderate": scores["class_recall_moderate"]}


def render(tables, about):
    def row(name, values, keys, fmt):
        return f"| {name} | " + " | ".join("-" if values.get(k) is None else fmt.format(values[k]) for k in keys) + " |"
    t31, keys31 = tables["table_3_1"], ("easy", "moderate", "hard", "inference_ms")
    lines = ["# The paper's tables, rerun", "", about, "",
             "## Table 3.1: VoxelNet AP (paper protocol, BEV, R11) and inference time", "",
             "| | easy | moderate | hard | ms |", "| --- | ---: | ---: | ---: | ---: |",
             row("paper", t31["paper"], keys31, "{:.2f}"), row("ours", t31["ours"], keys31, "{:.2f}"),
             row("ours, R40", dict(zip(keys31, t31["ours"]["r40"])), keys31, "{:.2f}"), ""]
    for name, title in (("table_3_2", "Table 3.2: classifier after stage 1"),
                        ("table_3_3", "Table 3.3: classifier after stage 2")):
        lines += [f"## {title}", "", "| | " + " | ".join(CLASSIFIER_KEYS) + " |", "| --- |" + " ---: |" * 6,
                  row("paper", tables[name]["paper"], CLASSIFIER_KEYS, "{:.4f}"),
                  row("ours", tables[name]["ours"], CLASSIFIER_KEYS, "{:.4f}"), ""]
    keys34 = tuple(PAPER["table_3_4"])
    lines += ["## Table 3.4: per-class accuracy", "", "| | " + " | ".join(keys34) + " |", "| --- |" + " ---: |" * 5,
              row("paper", tables["table_3_4"]["paper"], keys34, "{:.4f}"),
              row("ours", tables["table_3_4"]["ours"], keys34, "{:.4f}"), "",
              "## The fused system (not in the paper)", "",
              f"Official protocol, moderate, R40, 3D AP: {tables['fused']['official_r40_moderate']}; "
              f"2D AP: {tables['fused']['official_r40_moderate_bbox']}; paper protocol BEV (R40): "
              f"{tables['fused']['paper_r40_bev']}", "", format_class_recall(tables["fused"]["class_recall_moderate"]), ""]
    return "\n".join(lines)


def main(argv=None):
    p = command_parser("python paper_tables.py",
                       "Rerun the paper's Tables 3.1-3.4 (and the fused system's AP) from a VoxelNet run and a "
                       "classifier run, writing OUT/tables.md and OUT/tables.json beside the paper's figures.",
                       "python paper_tables.py --voxelnet-run runs/voxelnet --classifier-run runs/classifier "
                       "--data-root data/kitti --split val --out tables")
    p.add_argument("--voxelnet-run", required=True, help="a voxelnet_keras.train --out folder")
    p.add_argument("--classifier-run", required=True, help="a resnet_fastai.train --out folder")
    p.add_argument("--data-root", required=True, help="KITTI root holding training/ and ImageSets/")
    p.add_argument("--split", required=True, help="ImageSets name or a file of frame ids (paper: val)")
    p.add_argument("--out", type=out_folder, required=True, help="folder for tables.md, tables.json and the cached predictions")
    p.add_argument("--device", choices=["auto", "cpu", "cuda"], default="auto",
                   help="where the classifier runs: auto picks CUDA when torch sees a GPU")
    p.add_argument("--partial", action="store_true", help="tabulate runs that have not finished, marked as such")
    args = p.parse_args(argv)
    voxelnet_run, classifier_run, out = Path(args.voxelnet_run), Path(args.classifier_run), Path(args.out)
    try:                          # the data and both runs checked before a frame is predicted
        data = kitti.Dataset(args.data_root)
        ids = data.ids(args.split)
        data.check_labelled(ids, f"--split {args.split}, which the tables score")
        for path in (voxelnet_run / VOXELNET_FILE, voxelnet_run / "config.json",
                     classifier_run / "metrics.json", classifier_run / CLASSIFIER_FILE):
            if not path.is_file():
                raise FileNotFoundError(f"{path} not found: is that a finished training run?")
        missing = unfinished(voxelnet_run, classifier_run)
        if missing and not args.partial:
            raise ValueError("; ".join(missing) + " (finish them, or give --partial to tabulate them as they are)")
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    stage1, stage2, per_class, cnn_ms = classifier_tables(classifier_run)
    try:                                  # a frame's files missing or malformed, weights that do not load: one line
        lidar, fused = results(voxelnet_run, classifier_run, data, ids, out, args.device)
        tables = {"table_3_1": {"paper": PAPER["table_3_1"], "ours": voxelnet_table(data, ids, lidar)},
                  "table_3_2": {"paper": PAPER["table_3_2"], "ours": stage1},
                  "table_3_3": {"paper": PAPER["table_3_3"], "ours": stage2},
                  "table_3_4": {"paper": PAPER["table_3_4"], "ours": per_class},
                  "fused": fused_ap(data, ids, fused),
                  "classifier_inference_ms": {"paper": 32, "ours": cnn_ms}}
    except (FileNotFoundError, ValueError, UserError) as err:     # UserError: weights that do not load
        print(f"error: {err}", file=sys.stderr)
        return 2
    about = (f"Ours: data root `{data.root}`, split `{args.split}` ({len(ids)} frames); VoxelNet run "
             f"`{voxelnet_run}`, classifier run `{classifier_run}`; made on {platform.processor() or platform.machine()} "
             f"with {os.cpu_count()} cores. The paper: KITTI val, Colab GPU." +
             (f" **Partial: {'; '.join(missing)}.**" if missing else ""))
    tables["about"] = about
    write_text_atomic(out / "tables.json", json.dumps(tables, indent=2))
    write_text_atomic(out / "tables.md", render(tables, about))
    for run, kind in ((voxelnet_run, "voxelnet"), (classifier_run, "classifier")):
        for name in FIGURES[kind]:
            if (run / name).is_file():
                shutil.copy(run / name, out / name)
    print(render(tables, about))
    print(f"written in {time.perf_counter() - start:.0f} s: {out / 'tables.md'}, {out / 'tables.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
