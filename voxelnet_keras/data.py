"""The input pipeline: read, FOV crop, augment, voxelise, targets; batched with tf.data."""
from collections import Counter

import numpy as np

import kitti
from kitti.geometry import points_in_lidar_boxes
from kitti.frame import read_frame

from .anchors import make_anchors
from .augment import augment
from .paste import BankObject, paste_objects
from .targets import assign_targets
from .voxelize import voxel_shapes, voxelize


def kept_objects(objects, config):
    """The labels of the positive and ignored classes, in file order: the boxes `ground_truth` gives."""
    classes = config["classes"]
    return [o for o in objects if o.type in classes["positive"] or o.type in classes["ignored"]]


def ground_truth(objects, calib, config):
    """LiDAR boxes (G, 7) of the positive and ignored classes, and which are ignored."""
    classes = config["classes"]
    kept = kept_objects(objects, config)
    boxes = kitti.camera_to_lidar_boxes(np.array([o.box3d for o in kept]).reshape(-1, 7), calib)
    return boxes.astype(np.float32), np.array([o.type in classes["ignored"] for o in kept], bool)


def unseen(members, config):
    """Boxes holding fewer than `targets.min_points_in_box` of the frame's (FOV-cropped) points
    (`members` (N, G): which point lies in which box).
    A LiDAR detector cannot see them: their anchors are ignored, as an ignored class's are, not
    asked to be positive over empty space (a third of the synthetic frames' objects, all of
    occlusion 3, have no point; docs/deviations.md)."""
    return members.sum(0) < config["targets"]["min_points_in_box"]


CACHE_BYTES = 512 * 2 ** 20     # what FrameSource keeps of the frames it has read (about 0.33 MB a frame)


class FrameSource:
    """Turns frame ids of one data root into model inputs and training targets."""

    def __init__(self, root, config, augment=False, seed=0, cache_bytes=CACHE_BYTES):
        self.data = kitti.Dataset(root)
        self.config = config
        self.anchors = make_anchors(config)
        self.augment = augment
        self.seed = seed
        self.cache_bytes = cache_bytes
        self._frames, self._held = {}, 0
        self.bank = []

    def objects(self, frame_id):
        return self.data.labels(frame_id) if self.data.has_labels(frame_id) else []

    def frame(self, frame_id):
        """What stays the same from epoch to epoch: the cropped points, the LiDAR boxes, which
        are ignored and which point lies in which box (half of an example's numpy time). Kept,
        read-only, until `cache_bytes` are held."""
        if frame_id in self._frames:
            return self._frames[frame_id]
        frame = read_frame(self.data, frame_id, labels=True)        # the points in the camera's view (paper 2.1)
        points = frame.points
        boxes, ignored = ground_truth(frame.labels, frame.calib, self.config)
        members = points_in_lidar_boxes(points, boxes)            # counted once: for both uses
        kept = (points, boxes, ignored | unseen(members, self.config), members)
        size = sum(a.nbytes for a in kept)
        if self._held + size <= self.cache_bytes:
            for a in kept:
                a.flags.writeable = False
            self._frames[frame_id], self._held = kept, self._held + size
        return kept

    def fill_bank(self, ids):
        """The objects ground-truth sampling draws from (`augment.paste`): those of the pasted
        classes in frames `ids` (the training split) that are not ignored and hold at least
        `augment.paste_min_points` points."""
        pasted, least = self.pasted_classes(), self.config["augment"]["paste_min_points"]
        if not pasted:
            return
        for frame_id in ids:
            points, boxes, ignored, members = self.frame(frame_id)
            names = [o.type for o in kept_objects(self.objects(frame_id), self.config)]
            for g, name in enumerate(names):
                if name in pasted and not ignored[g] and members[:, g].sum() >= least:
                    self.bank.append(BankObject(frame_id, name, boxes[g].copy(), points[members[:, g]].copy()))

    def pasted_classes(self):
        """The classes ground-truth sampling pastes (`augment.paste` above 0), in config order; none
        without augmentation."""
        return [name for name, count in self.config["augment"]["paste"].items() if count] if self.augment else []

    def bank_report(self):
        """One line on what ground-truth sampling draws from: the bank's objects of each pasted class,
        and the pasted classes it holds none of (so none is pasted); None when nothing is pasted."""
        pasted = self.pasted_classes()
        if not pasted:
            return None
        held = Counter(o.name for o in self.bank)
        line = (f"ground-truth sampling: a bank of {', '.join(f'{held[n]} {n}' for n in pasted)} "
                f"(objects with at least {self.config['augment']['paste_min_points']} points)")
        missing = [n for n in pasted if not held[n]]
        return line + (f"; no {', '.join(missing)} of the training split qualifies, so none is pasted" if missing else "")

    def example(self, frame_id, epoch=0):
        rng = np.random.default_rng([self.seed, epoch, int(frame_id)])
        points, boxes, ignored, members = self.frame(frame_id)
        if self.augment:
            if self.bank:
                points, boxes, ignored, members = paste_objects(points, boxes, ignored, members, self.bank,
                                                                self.config["augment"]["paste"], rng, frame_id)
            points, boxes = augment(points, boxes, rng, self.config, members)
        voxels = voxelize(points, self.config, rng)
        labels, residuals = assign_targets(self.anchors, boxes, ignored, self.config)
        return {**voxels, "labels": labels, "residuals": residuals}


TARGET_SHAPES = {"labels": ((None,), "int8"), "residuals": ((None, 7), "float32")}    # one row per anchor


def epoch_order(n, seed, epoch, shuffle, step_frames=1, skip_steps=0, worker=0, workers=1, whole_steps=False):
    """The frame indices one worker reads in an epoch: the (seed, epoch) permutation (or 0..n-1),
    less the `skip_steps` steps already done (a resumed epoch). Each step takes `step_frames`
    frames from every worker, each worker its own slice of the step; with `whole_steps` (more
    than one replica: each needs a frame) the frames that would leave the last step short are
    left out."""
    order = np.random.default_rng([seed, epoch]).permutation(n) if shuffle else np.arange(n)
    per_step = step_frames * workers
    if whole_steps:
        order = order[:n // per_step * per_step]
    steps = -(-len(order) // per_step)
    padded = np.full(steps * per_step, -1)
    padded[:len(order)] = order
    mine = padded.reshape(steps, workers, step_frames)[skip_steps:, worker].ravel()
    return mine[mine >= 0]


def tf_dataset(source, ids, batch_size, epoch=0, order=None):
    """tf.data pipeline over `ids` in `order` (indices into ids, e.g. from `epoch_order`; default
    as listed); `epoch` seeds the augmentation. Voxel counts are padded per batch (padding has 0 points)."""
    from .backend import tf
    order = np.arange(len(ids)) if order is None else order

    def generate():
        for i in order:
            yield source.example(ids[i], epoch)

    shapes = {**voxel_shapes(source.config), **TARGET_SHAPES}
    ds = tf.data.Dataset.from_generator(generate, output_signature={k: tf.TensorSpec(s, d) for k, (s, d) in shapes.items()})
    padding = {k: tf.constant(-1 if k == "labels" else 0, d) for k, (_, d) in shapes.items()}
    # No autotuning: nothing here is tunable (one generator, a fixed prefetch), and its model
    # thread, which sleeps 10 ms, 20 ms, ... up to 60 s between rounds, holds up the iterator's
    # teardown until it wakes: every epoch ran to the next of 20.5 / 41 / 82 / 142 s (docs/dev/experiments.md).
    options = tf.data.Options()
    options.autotune.enabled = False
    return ds.padded_batch(batch_size, padding_values=padding).prefetch(2).with_options(options)
