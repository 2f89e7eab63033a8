"""`python fusion.py --split S --low-light-study`: the classifier's accuracy on the labelled boxes
and the fused AP as the camera image darkens (pixel ** gamma), with the LiDAR detections unchanged."""
import json

import numpy as np

from kitti.io import save_figure_atomic, write_text_atomic

DARKNESS = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0)


def low_light_study(at_darkness, out):
    """`at_darkness(gamma, folder)`: the split fused at that darkness into the folder, as (LiDAR boxes per
    frame, evaluate_split's scores, the classifier's accuracy on the labelled and on the projected boxes)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = []
    for gamma in DARKNESS:
        sub = out / f"darken_{gamma:g}"
        sub.mkdir(parents=True, exist_ok=True)
        boxes, scores, accuracy, accuracy_projected = at_darkness(gamma, sub)
        rows.append({"gamma": gamma, "classification_accuracy": accuracy,
                     "classification_accuracy_projected": accuracy_projected,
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
