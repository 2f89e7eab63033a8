"""`fusion.py --low-light-study`: the split fused at each darkness, the detector run once per frame
(the cloud does not change with the light) and the classifier at every gamma; the classifier's
accuracy on the labelled and on the projected boxes, and the fused and LiDAR AP, against darkness
(paper 1.5: "even in low-light situations, the LiDAR would still be able to perform object
detection")."""
import json

import numpy as np

from kitti.frame import read_frame
from kitti.io import save_figure_atomic, write_text_atomic

from .evaluation import classifier_accuracy, evaluate_split, label_classes
from .outputs import write_fused

DARKNESS = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0)    # the gammas


def low_light_study(fusion, data, ids, out, options):
    """Fuse `ids` into OUT/darken_<gamma>/ at each gamma of DARKNESS; OUT/low_light.json and .png."""
    subs = {gamma: out / f"darken_{gamma:g}" for gamma in DARKNESS}
    for sub in subs.values():
        sub.mkdir(parents=True, exist_ok=True)
    for frame_id in ids:
        frame = read_frame(data, frame_id, image=True, labels=True)
        detections = fusion.detector.detect(frame, options.score_threshold)
        for gamma, sub in subs.items():
            fused = fusion.classify(frame, detections, gamma)
            write_fused(fused, sub, fusion.config, options, quiet=True, labelled=label_classes(fusion.classifier, fused))
    rows = []
    for gamma, sub in subs.items():
        scores, accuracy = evaluate_split(data, ids, sub), classifier_accuracy(sub, ids)
        rows.append({"gamma": gamma, "classification_accuracy": accuracy["labels"],
                     "classification_accuracy_projected": accuracy["projected"],
                     "fused_ap_moderate": float(np.mean([scores["official"]["r40"][c]["bbox"][1]
                                                         for c in ("Car", "Pedestrian", "Cyclist")])),
                     "lidar_ap_moderate": scores["paper"]["r40"]["All"]["bev"][1]})
    boxes = [[[d["lidar_box"] for d in json.loads((sub / f"{i}.json").read_text())["detections"]] for i in ids]
             for sub in subs.values()]
    summary = {"rows": rows, "lidar_detections_unchanged": all(b == boxes[0] for b in boxes)}
    write_text_atomic(out / "low_light.json", json.dumps(summary, indent=2))
    plot(rows, out / "low_light.png")
    for r in rows:
        print(f"gamma {r['gamma']:>4}: accuracy {r['classification_accuracy']:.3f} (projected boxes "
              f"{r['classification_accuracy_projected']:.3f}), fused AP {r['fused_ap_moderate']:.2f}, "
              f"LiDAR AP {r['lidar_ap_moderate']:.2f}")
    print(f"LiDAR detections unchanged across darkness: {summary['lidar_detections_unchanged']}")


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5))
    g = [r["gamma"] for r in rows]
    ax.plot(g, [r["classification_accuracy"] for r in rows], "o-", label="classifier accuracy (GT boxes)")
    ax.plot(g, [r["fused_ap_moderate"] / 100 for r in rows], "s-", label="fused AP, moderate (official, mean)")
    ax.plot(g, [r["lidar_ap_moderate"] / 100 for r in rows], "^--", label="LiDAR AP, moderate (paper protocol)")
    ax.set_xlabel("darkness gamma (pixel ** gamma)"), ax.set_ylim(0, 1.05), ax.legend(fontsize=8)
    ax.set_title("Low light: the camera fades, the LiDAR does not")
    save_figure_atomic(fig, path, dpi=100, bbox_inches="tight")
    plt.close(fig)
