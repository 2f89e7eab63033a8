"""A detector trained on synthetic scenes, run on real KITTI frames it never saw: what it finds and what
it draws that is not there.

python -m tools.real_frames --weights RUN/voxelnet.weights.h5 --data-root ../shared/kitti_sample --split sample
    --threshold T --out DIR

Per frame: the labelled objects of the paper's five classes inside the detector's range (its
point_range, in the camera's view) and whether a box at the threshold overlaps each at BEV IoU 0.5
and at 0.7; the boxes that overlap no labelled object (nor a DontCare region's object) at 0.5 are
false. Writes DIR/<id>.png (the image) and DIR/<id>_bev.png (the bird's-eye view), the labels in
magenta beside the detections, and DIR/real_frames.json; prints a table. Nothing here tunes anything:
the threshold is the one val chose.
"""
import json
import sys
from pathlib import Path

import numpy as np

IOUS = (0.5, 0.7)


def in_range(lidar_boxes, config):
    """Boxes whose centre lies inside the detector's point_range (x, y)."""
    r = config["point_range"]
    return ((lidar_boxes[:, 0] >= r["x"][0]) & (lidar_boxes[:, 0] < r["x"][1])
            & (lidar_boxes[:, 1] >= r["y"][0]) & (lidar_boxes[:, 1] < r["y"][1]))


def frame_counts(labels, detections, calib, config):
    """{objects in range, found at each IoU, false boxes, boxes}: each labelled object takes the best-overlapping
    box; a box overlapping no labelled object of any type at 0.5 is false."""
    import kitti
    from kitti.eval import PAPER
    from kitti.geometry import lidar_bev_rects
    objects = [o for o in labels if o.type in PAPER]
    known = [o for o in labels if o.type != "DontCare"]
    boxes = kitti.camera_to_lidar_boxes(np.array([o.box3d for o in objects]).reshape(-1, 7), calib)
    inside = in_range(boxes, config)
    dets = detections.lidar
    overlap = kitti.bev_iou(lidar_bev_rects(boxes), lidar_bev_rects(dets)) if len(dets) else np.zeros((len(boxes), 0))
    best = overlap.max(1) if overlap.shape[1] else np.zeros(len(boxes))
    everything = kitti.camera_to_lidar_boxes(np.array([o.box3d for o in known]).reshape(-1, 7), calib)
    any_overlap = kitti.bev_iou(lidar_bev_rects(dets), lidar_bev_rects(everything)) if len(known) and len(dets) \
        else np.zeros((len(dets), 0))
    false = int(np.sum(any_overlap.max(1) < 0.5)) if any_overlap.shape[1] else len(dets)
    return {"objects": int(inside.sum()), **{f"found_{iou}": int(np.sum(inside & (best >= iou))) for iou in IOUS},
            "cars": int(np.sum(inside & np.array([o.type == "Car" for o in objects], bool))),
            **{f"cars_found_{iou}": int(np.sum(inside & (best >= iou) & np.array([o.type == "Car" for o in objects],
                                                                               bool))) for iou in IOUS},
            "false": false, "boxes": len(dets)}


def write_sheet(out, ids, path, height=188):
    """Each frame's two pictures in one row, scaled to `height`, the rows stacked: one JPEG."""
    import cv2
    from kitti.io import write_bytes_atomic
    rows = []
    for frame in ids:
        image, bev = (cv2.imread(str(out / f"{frame}{suffix}.png")) for suffix in ("", "_bev"))
        scaled = [cv2.resize(p, (round(p.shape[1] * height / p.shape[0]), height), interpolation=cv2.INTER_AREA)
                  for p in (image, bev)]
        cv2.putText(scaled[0], frame, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1, cv2.LINE_AA)
        rows.append(np.hstack(scaled))
    width = max(r.shape[1] for r in rows)
    sheet = np.vstack([np.pad(r, ((0, 4), (0, width - r.shape[1]), (0, 0))) for r in rows])
    write_bytes_atomic(path, cv2.imencode(".jpg", sheet, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes())


def main(argv=None):
    from kitti.cli import command_parser, fail, out_folder, probability
    p = command_parser("python -m tools.real_frames",
                       "Run a trained VoxelNet on real KITTI frames and count, per frame, the labelled objects in "
                       "its range found at BEV IoU 0.5 and 0.7 and the false boxes at the threshold; draws each "
                       "frame with its labels.",
                       "python -m tools.real_frames --weights R/seed0/voxelnet.weights.h5 --data-root "
                       "../shared/kitti_sample --split sample --threshold 0.45 --out docs/real_frames")
    p.add_argument("--weights", required=True, help="a .weights.h5 of voxelnet_keras.train (config.json beside it), "
                   "or its run folder")
    p.add_argument("--data-root", required=True, help="KITTI root of the real frames")
    p.add_argument("--split", required=True, help="ImageSets name or a file of frame ids")
    p.add_argument("--threshold", type=probability, required=True, help="the score threshold val chose")
    p.add_argument("--out", type=out_folder, required=True, help="folder for the pictures and real_frames.json")
    p.add_argument("--sheet", help="also one JPEG of every frame at half size, image beside bird's-eye view (for docs)")
    args = p.parse_args(argv)
    import kitti
    from kitti.drawing import bev_picture, image_picture
    from kitti.frame import read_frame
    from kitti.io import write_png_atomic, write_text_atomic
    from voxelnet_keras.config import load_config, weights_config
    from voxelnet_keras.predict import Detector
    try:
        config = load_config(weights_config(args.weights))
        data = kitti.Dataset(args.data_root)
        ids = data.ids(args.split)
        detector = Detector(config, args.weights, "auto")
    except (FileNotFoundError, ValueError) as err:
        fail(err)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = {}
    for frame in ids:
        f = read_frame(data, frame, image=True, labels=True)
        detections = detector.detect(f, args.threshold)
        rows[frame] = frame_counts(f.labels, detections, f.calib, config)
        truth, unclassified = kitti.Detections.of_labels(f.labels, f.calib, f.image_shape), [None] * len(detections)
        write_png_atomic(out / f"{frame}.png", image_picture(f.image, detections, unclassified, unclassified, truth))
        write_png_atomic(out / f"{frame}_bev.png", bev_picture(f.points, detections, unclassified, config, f.calib,
                                                              f.image_shape, truth))
    if args.sheet:
        write_sheet(out, ids, args.sheet)
    total = {k: sum(r[k] for r in rows.values()) for k in next(iter(rows.values()))}
    write_text_atomic(out / "real_frames.json", json.dumps({"weights": str(args.weights), "threshold": args.threshold,
                                                            "frames": rows, "total": total}, indent=2))
    print("frame    objects in range  found @0.5  @0.7   cars  found @0.5  @0.7   false boxes / boxes")
    for frame, r in {**rows, "all": total}.items():
        print(f"{frame:<8} {r['objects']:>16} {r['found_0.5']:>11} {r['found_0.7']:>5} {r['cars']:>6} "
              f"{r['cars_found_0.5']:>11} {r['cars_found_0.7']:>5}   {r['false']:>5} / {r['boxes']}")
    print(f"false boxes a frame: {total['false'] / len(rows):.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
