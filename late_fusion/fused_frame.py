"""One frame fused: the detector's boxes, each box's class probabilities, and what the results,
the frame's JSON and the pictures take of them."""
import dataclasses

import numpy as np

import kitti
from kitti.frame import Frame
from voxelnet_keras.predict import STAGES as DETECTOR_STAGES

DEFAULT_SCORE = "product"    # measured against "detector" on the sample frames and synthetic val (docs/deviations.md)
STAGES = (*DETECTOR_STAGES, "project", "classify")


@dataclasses.dataclass(frozen=True)
class FusedFrame:
    """The frame read, the detector's boxes, each box's class probabilities (None where it was not
    classified, and then the reason), the image as classified (darkened by `gamma`), the time of
    each stage."""
    frame: Frame
    detections: kitti.Detections
    probabilities: list          # per box: {class: p} or None
    unclassified_reasons: list   # per box: None, or why it has no class
    image: np.ndarray
    gamma: float
    timing: dict

    def classes(self):
        return [max(p, key=p.get) if p else None for p in self.probabilities]

    def class_probability(self):
        """Per box, the probability of its class (None where unclassified)."""
        return [max(p.values()) if p else None for p in self.probabilities]

    def scores(self, rule=DEFAULT_SCORE):
        """The results' score: the VoxelNet score ("detector"), or its product with the class
        probability ("product"; an unclassified box keeps the detector's score)."""
        probability = np.array([p if p is not None and rule == "product" else 1.0 for p in self.class_probability()])
        return self.detections.score * probability

    def objects(self, score=DEFAULT_SCORE):
        """KITTI result lines: every box in the image; an unclassified one keeps type Object."""
        return self.detections.objects([c or "Object" for c in self.classes()], self.scores(score))

    def records(self):
        """Per box, what the frame's JSON holds."""
        d, inside = self.detections, self.detections.in_image
        return [{"lidar_box": d.lidar[k].tolist(), "camera_box": d.camera[k].tolist(), "alpha": float(d.alpha[k]),
                 "voxelnet_score": float(d.score[k]), "box2d": d.box2d[k].tolist() if inside[k] else None,
                 "class": c, "probability": q, "class_probabilities": p, "unclassified_reason": r}
                for k, (c, q, p, r) in enumerate(zip(self.classes(), self.class_probability(), self.probabilities,
                                                     self.unclassified_reasons))]

    def table(self):
        """The printed table: one row per box, then each stage's milliseconds."""
        records = self.records()
        lines = [f"frame {self.frame.id}: {len(records)} detection(s)" +
                 ("" if records else " - nothing found, empty outputs written")]
        if records:
            lines.append(f"  {'class':<11} {'prob':>5} {'score':>6} {'x':>7} {'y':>7} {'z':>6}  2D box / note")
        for d in records:
            x, y, z = d["lidar_box"][:3]
            note = " ".join(f"{v:.0f}" for v in d["box2d"]) if d["box2d"] else ""
            if d["unclassified_reason"]:
                note += f" ({d['unclassified_reason']})"
            prob = f"{d['probability']:.2f}" if d["probability"] is not None else "-"
            lines.append(f"  {d['class'] or '-':<11} {prob:>5} {d['voxelnet_score']:6.3f} {x:7.2f} {y:7.2f} {z:6.2f}  "
                         f"{note}")
        lines.append("  ms: " + ", ".join(f"{s} {1000 * self.timing.get(s, 0):.1f}" for s in STAGES) +
                     f", total {1000 * sum(self.timing.get(s, 0) for s in STAGES):.1f}")
        return "\n".join(lines)
