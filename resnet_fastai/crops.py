"""Crop the labelled 2D boxes of the five classes from image_2, balanced per class (paper 2.1).

python -m resnet_fastai.crops --data-root R --split train --out CROPS [--per-class 1000] [--seed 0]
"""
import dataclasses
import sys
from collections import Counter
from pathlib import Path

import numpy as np

import kitti
from kitti.geometry import crop_box, projected_box2d
from kitti.io import write_csv_atomic, write_png_atomic

from . import CLASSES

MANIFEST_FIELDS = ["path", "frame", "index", "class", "x1", "y1", "x2", "y2", "truncation", "occlusion"]


def collect(data, ids, boxes="labels", progress=True):
    """Every labelled object of the split: (frame, index, object), and counts of all types.
    boxes="projected" replaces each object's 2D box with its projected 3D box."""
    from fastprogress.fastprogress import progress_bar
    found, counts = [], Counter()
    for frame in (progress_bar(ids) if progress else ids):
        objects = data.labels(frame)
        if boxes == "projected":
            calib, shape = data.calib(frame), data.image_shape(frame)
        for index, obj in enumerate(objects):
            counts[obj.type] += 1
            if obj.type in CLASSES:
                if boxes == "projected":
                    obj = dataclasses.replace(obj, box2d=projected_box2d(obj, calib, shape))
                found.append((frame, index, obj))
    return found, counts


def balance(found, per_class, seed):
    """At most `per_class` of each class, chosen at random with `seed`; sorted for stable output."""
    rng = np.random.default_rng(seed)
    chosen = []
    for cls in CLASSES:
        mine = [f for f in found if f[2].type == cls]
        pick = rng.choice(len(mine), min(per_class, len(mine)), replace=False) if mine else []
        chosen += [mine[i] for i in sorted(pick)]
    return chosen


def write_crops(data, chosen, out, progress=True):
    from fastprogress.fastprogress import progress_bar
    rows = []
    by_frame = {}
    for frame, index, obj in chosen:
        by_frame.setdefault(frame, []).append((index, obj))
    for frame in (progress_bar(sorted(by_frame)) if progress else sorted(by_frame)):
        image = data.image(frame)
        for index, obj in by_frame[frame]:
            crop = crop_box(image, obj.box2d)
            if crop is None:
                continue
            rel = Path(obj.type) / f"{frame}_{index}.png"
            write_png_atomic(out / rel, crop)
            rows.append({"path": rel.as_posix(), "frame": frame, "index": index, "class": obj.type,
                         **dict(zip(("x1", "y1", "x2", "y2"), obj.box2d)), "truncation": obj.truncation,
                         "occlusion": obj.occlusion})
    return rows


def plot_counts(counts, path):
    from .plots import plt, save_figure
    names = [n for n, _ in counts.most_common()]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.bar(names, [counts[n] for n in names], color=["C0" if n in CLASSES else "0.6" for n in names])
    ax.set_ylabel("count"), ax.set_title("Objects per class before balancing (paper Fig. 2.2)")
    plt.setp(ax.get_xticklabels(), rotation=30, ha="right")
    save_figure(fig, path)


def plot_examples(out, rows, path, per_class=6, seed=0):
    import cv2
    from .plots import plt, save_figure
    rng = np.random.default_rng(seed)
    fig, axes = plt.subplots(len(CLASSES), per_class, figsize=(per_class * 1.6, len(CLASSES) * 1.6), squeeze=False)
    for r, cls in enumerate(CLASSES):
        mine = [row for row in rows if row["class"] == cls]
        pick = rng.choice(len(mine), min(per_class, len(mine)), replace=False) if mine else []
        for c in range(per_class):
            ax = axes[r, c]
            ax.axis("off")
            if c < len(pick):
                img = cv2.imread(str(out / mine[pick[c]]["path"]))[:, :, ::-1]
                ax.imshow(img)
            if c == 0:
                ax.set_title(cls, fontsize=9, loc="left")
    fig.suptitle("Examples of the classifier's data (paper Fig. 2.1)")
    save_figure(fig, path)


def make_crops(root, split, out, per_class=1000, seed=0, progress=True, boxes="labels"):
    data = kitti.Dataset(root)
    ids = data.ids(split)
    data.check_labelled(ids, f"split {split!r}, whose labelled boxes are cropped")     # before minutes of reading
    found, counts = collect(data, ids, boxes, progress)
    short = {c: counts[c] for c in CLASSES if counts[c] < per_class}
    if short:
        print(f"warning: fewer than --per-class {per_class} crops of {', '.join(f'{c} ({n})' for c, n in short.items())} "
              f"in split {split!r}; --split trainval holds about twice as many (and leaks val into the fused "
              "evaluation)", file=sys.stderr)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = write_crops(data, balance(found, per_class, seed), out, progress)
    write_csv_atomic(out / "manifest.csv", rows, MANIFEST_FIELDS)
    plot_counts(counts, out / "class_counts.png")
    plot_examples(out, rows, out / "examples.png", seed=seed)
    return rows, counts


def main(argv=None):
    from kitti.cli import command_parser, out_folder, positive_int, random_seed
    p = command_parser("python -m resnet_fastai.crops",
                       "Cut the labelled objects of the five classes out of image_2 into an ImageNet-style "
                       "folder, balanced to --per-class crops per class (paper: 1000), with Figs. 2.1 and 2.2.",
                       "python -m resnet_fastai.crops --data-root data/kitti --split train --out data/crops")
    p.add_argument("--data-root", required=True, help="KITTI root holding training/ and ImageSets/")
    p.add_argument("--split", default="train", help="ImageSets name or a file of frame ids")
    p.add_argument("--out", type=out_folder, required=True, help="crops folder to write (one subfolder per class)")
    p.add_argument("--per-class", type=positive_int, default=1000, help="crops kept per class")
    p.add_argument("--seed", type=random_seed, default=0, help="seed of the balancing draw")
    p.add_argument("--boxes", choices=["labels", "projected"], default="labels",
                   help="labels: the labelled 2D boxes (the paper's); projected: the 3D labels projected, as the "
                        "classifier sees VoxelNet's boxes at fusion time")
    args = p.parse_args(argv)
    try:
        rows, counts = make_crops(args.data_root, args.split, args.out, args.per_class, args.seed, boxes=args.boxes)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    kept = Counter(r["class"] for r in rows)
    print("before balancing: " + ", ".join(f"{k} {v}" for k, v in counts.most_common()))
    print("crops written:    " + ", ".join(f"{c} {kept[c]}" for c in CLASSES))
    return 0


if __name__ == "__main__":
    sys.exit(main())
