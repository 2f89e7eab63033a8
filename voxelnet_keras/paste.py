"""Ground-truth sampling (SECOND, Yan et al. 2018, 3.3): objects of other training frames, with
their points, pasted where they stood into the frame being trained on."""
from dataclasses import dataclass

import numpy as np

from kitti.geometry import lidar_bev_rects, points_in_lidar_boxes
from kitti.iou import bev_iou


@dataclass(frozen=True)
class BankObject:
    frame_id: str
    name: str
    box: np.ndarray          # (7,) LiDAR box
    points: np.ndarray       # (n, 4) its points, as scanned in its own frame


def paste_objects(points, boxes, ignored, members, bank, counts, rng, frame_id):
    """Draw `counts[name]` objects of each class from `bank` (other frames' only) and paste each
    whose bird's-eye footprint overlaps no box of the frame nor one pasted before it: the frame's
    points inside a pasted box are taken out and the object's own put in. Returns the points,
    boxes, ignored flags and `members` (which point lies in which box), all four unchanged where
    nothing was pasted."""
    drawn = []
    for name, count in counts.items():
        pool = [o for o in bank if o.name == name and o.frame_id != frame_id]
        if count and pool:
            drawn += [pool[i] for i in rng.choice(len(pool), min(count, len(pool)), replace=False)]
    kept = []
    for obj in drawn:
        taken = np.concatenate([boxes, [o.box for o in kept]]) if kept else boxes
        if len(taken) and bev_iou(lidar_bev_rects(obj.box[None]), lidar_bev_rects(taken)).max() > 0:
            continue
        kept.append(obj)
    if not kept:
        return points, boxes, ignored, members
    new_boxes = np.stack([o.box for o in kept]).astype(boxes.dtype)
    outside = ~points_in_lidar_boxes(points, new_boxes).any(1)
    pasted = np.concatenate([o.points for o in kept]).astype(points.dtype)
    all_boxes = np.concatenate([boxes, new_boxes])
    # the frame's points left lie in none of the new boxes: only the pasted points' rows are new
    members = np.concatenate([np.pad(members[outside], ((0, 0), (0, len(kept)))),
                              points_in_lidar_boxes(pasted, all_boxes)])
    ignored = np.concatenate([ignored, np.zeros(len(kept), bool)])
    return np.concatenate([points[outside], pasted]), all_boxes, ignored, members
