"""The scores of a fused split: kitti.eval's official and paper protocols over the result files,
and the classifier alone on the labelled objects, from the answers each frame's JSON keeps."""
import json

import numpy as np

import kitti
from kitti.geometry import crop_box, projected_box2d

from .system import large_enough

BOXES = ("labels", "projected")      # the labelled 2D box, or the labelled 3D box projected


def label_classes(classifier, fused):
    """The classifier on the frame's labelled objects of its classes, in the image as fused
    (darkened by its gamma): cropped by their labelled 2D boxes (what it was trained on) and by
    their projected 3D boxes (what it sees at fusion time, from VoxelNet). Per object, its type and
    the class named from each crop (None where the crop is too small)."""
    frame = fused.frame
    objects = [o for o in frame.labels or () if o.type in classifier.classes]
    crops, where = [], []
    for o in objects:
        for box in (o.box2d, projected_box2d(o, frame.calib, frame.image_shape)):
            crop = crop_box(fused.image, box)
            where.append(len(crops) if large_enough(crop) else None)
            crops += [crop] if large_enough(crop) else []
    names = classifier.predict(crops)[0] if crops else []
    answers = [None if k is None else names[k] for k in where]
    return [{"type": o.type, **dict(zip(BOXES, answers[2 * n:2 * n + 2]))} for n, o in enumerate(objects)]


def classifier_accuracy(out, ids):
    """Per kind of box, the share of labelled objects the classifier named right (OUT/<id>.json's
    `labelled_objects`); NaN where none was cropped."""
    answers = [a for i in ids for a in json.loads((out / f"{i}.json").read_text()).get("labelled_objects", [])]
    return {b: float(np.mean([a[b] == a["type"] for a in answers if a[b] is not None]))
            if any(a[b] is not None for a in answers) else float("nan") for b in BOXES}


def evaluate_split(data, ids, out):
    """OUT/<id>.txt against the labels: kitti.eval's official and paper protocols, and each
    class's moderate recall."""
    from kitti.eval import class_recall, evaluate_frames
    gts = [data.labels(i) for i in ids]
    dets = [kitti.read_labels(out / f"{i}.txt", need_score=True) for i in ids]
    return {"official": evaluate_frames(gts, dets, "official"), "paper": evaluate_frames(gts, dets, "paper"),
            "class_recall_moderate": class_recall(gts, dets)}


def print_scores(scores):
    from kitti.eval import format_class_recall, format_table
    print(format_table(scores["official"]))
    print(format_table(scores["paper"]))
    print(format_class_recall(scores["class_recall_moderate"]))
    print("classifier accuracy on the labelled objects, cropped by their label boxes {labels:.3f}, by their "
          "projected 3D boxes {projected:.3f}".format(**scores["classifier_accuracy"]))
