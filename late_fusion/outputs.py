"""A fused frame's files: its KITTI results, its JSON, the two pictures and the printed table."""
import dataclasses
import json

import kitti
from kitti.drawing import bev_picture, image_picture
from kitti.io import write_png_atomic, write_text_atomic

from .fused_frame import DEFAULT_SCORE


@dataclasses.dataclass(frozen=True)
class FrameOptions:
    """What the frame loop takes of the command line."""
    score_threshold: float | None = None     # VoxelNet's; None: the config's
    darken: float = 1.0                      # camera gamma before classification
    score: str = DEFAULT_SCORE               # the results' score rule (FusedFrame.scores)
    show_gt: bool = False                    # draw the labels too
    classify_labels: bool = False            # also classify the labelled objects (evaluation.label_classes)


def write_fused(fused, out, config, options, quiet=False, labelled=None):
    """OUT/<id>.txt (KITTI results) and OUT/<id>.json (every box, and `labelled`: the classifier's
    answers on the labelled objects, where given); unless quiet, OUT/<id>.png and OUT/<id>_bev.png
    and the table."""
    frame, records, objects = fused.frame, fused.records(), fused.objects(options.score)
    classes, probabilities = fused.classes(), fused.class_probability()
    record = {"frame": frame.id, "darken": fused.gamma, "detections": records}
    if labelled is not None:
        record["labelled_objects"] = labelled
    if not quiet:
        print(fused.table())
        truth = (kitti.Detections.of_labels(frame.labels, frame.calib, frame.image_shape)
                 if options.show_gt and frame.labels else None)
        picture = image_picture(fused.image, fused.detections, classes, probabilities, truth)
        bev = bev_picture(frame.points, fused.detections, classes, config, frame.calib, frame.image_shape, truth)
        write_png_atomic(out / f"{frame.id}.png", picture)
        write_png_atomic(out / f"{frame.id}_bev.png", bev)
    kitti.write_labels(out / f"{frame.id}.txt", objects)
    write_text_atomic(out / f"{frame.id}.json", json.dumps(record, indent=2))
