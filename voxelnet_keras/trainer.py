"""The training loop: a Trainer holds the model, the optimizer (with its moving average of the
weights, where the config asks), the tf.distribute strategy and the checkpoint, and runs one epoch
step by step: micro-batches accumulated into an optimizer step, step checkpoints, the NaN guard.

Not `model.fit`: a step checkpoint must also hold where the epoch stands (its micro-batches done and
the running sums of its history row), so that a run killed mid-epoch resumes on the same frames with
the same weights; and the gradients are summed across replicas and micro-batches in our own
accumulators, the effective batch staying --batch-size for any number of replicas."""
import contextlib
import dataclasses
import math
import time
from pathlib import Path

import keras
import numpy as np

import kitti
from kitti.eval import evaluate_frames

from .backend import tf
from .data import epoch_order, tf_dataset
from .history import LOSSES, SCORES, VALIDATION
from .loss import voxelnet_loss
from .model import build_model
from .postprocess import detect

CHECKPOINT_SECONDS = 15 * 60      # default step-checkpoint interval: what a Colab disconnect may cost


class LossNotFinite(FloatingPointError):
    """The loss became NaN or infinite: the run stops, its last good checkpoint kept."""


@dataclasses.dataclass(frozen=True)
class TrainPlan:
    """How a run trains besides its config: the precision, each replica's micro-batch and how many
    micro-batches one optimizer step sums, the seed, and this worker's checkpoints."""
    precision: str              # fp32, bf16 or fp16 (auto resolved)
    micro: int                  # frames a replica computes at once
    accum: int                  # micro-batches summed into one optimizer step
    seed: int
    checkpoints: Path           # this worker's checkpoint folder
    checkpoint_every: int = 0   # optimizer steps between step checkpoints (0: every CHECKPOINT_SECONDS)

@dataclasses.dataclass
class EpochSums:
    """An epoch's running sums, of which its history row is made (checkpointed mid-epoch)."""
    losses: np.ndarray          # total, classification, regression: summed over the micro-batches
    counts: np.ndarray          # score_counts, summed
    grad_norm: float = 0.0      # summed over the optimizer steps
    optimizer_steps: int = 0
    seconds: float = 0.0

    SIZE = 10

    @classmethod
    def from_vector(cls, v):
        return cls(v[:3].copy(), v[3:7].copy(), float(v[7]), int(v[8]), float(v[9]))

    def vector(self):
        return np.concatenate([self.losses, self.counts, [self.grad_norm, self.optimizer_steps, self.seconds]])

    def row(self, micro_batches):
        return {**dict(zip(LOSSES, self.losses / micro_batches)), **dict(zip(SCORES, score_summary(self.counts))),
                "grad_norm": self.grad_norm / max(self.optimizer_steps, 1), "seconds": round(self.seconds, 1)}


def score_counts(score_logits, labels, threshold):
    """(sum of the positives' probabilities, positives, negatives at or above `threshold`,
    negatives): what says whether the score head is learning, summed over a micro-batch."""
    p = tf.reshape(tf.sigmoid(tf.cast(score_logits, tf.float32)), tf.shape(labels))
    pos, neg = labels == 1, labels == 0
    count = lambda mask: tf.reduce_sum(tf.cast(mask, tf.float32))
    return tf.stack([tf.reduce_sum(tf.where(pos, p, 0.0)), count(pos), count(neg & (p >= threshold)), count(neg)])


def score_summary(counts):
    """Mean positive probability and share of negatives above the threshold from summed counts."""
    return counts[0] / max(counts[1], 1), counts[2] / max(counts[3], 1)


def make_optimizer(train_cfg):
    """SGD with momentum (the paper's), or Adam / AdamW (decoupled weight decay) where a config asks;
    with `ema_decay` the optimizer also keeps an exponential moving average of the weights (Keras's
    use_ema: updated after every step, a checkpointed optimizer variable, so a resumed run keeps it)."""
    name, decay = train_cfg["optimizer"], train_cfg["ema_decay"]
    common = {"learning_rate": train_cfg["learning_rate"], "global_clipnorm": train_cfg["clipnorm"],
              "use_ema": decay is not None, "ema_momentum": 0.99 if decay is None else decay}
    if name == "adamw":
        return keras.optimizers.AdamW(weight_decay=train_cfg["weight_decay"], **common)
    if name == "adam":
        return keras.optimizers.Adam(**common)
    return keras.optimizers.SGD(momentum=train_cfg["momentum"], **common)


@contextlib.contextmanager
def averaged_weights(model, optimizer, ema):
    """Inside: the model holds the moving average of its weights (what validation scores and the
    saved weights carry); after: the trained weights again. Without `ema`: the weights as they are."""
    if not ema:
        yield
        return
    trained = [v.numpy() for v in model.trainable_variables]
    optimizer.finalize_variable_values(model.trainable_variables)
    try:
        yield
    finally:
        for variable, value in zip(model.trainable_variables, trained):
            variable.assign(value)


class Trainer:
    def __init__(self, config, strategy, plan):
        """A model and optimizer built for `config` under `strategy`, trained as `plan` says; resume()
        then restores a run's last checkpoint, if it has one."""
        self.config, self.strategy = config, strategy
        self.precision, self.micro, self.accum, self.seed = plan.precision, plan.micro, plan.accum, plan.seed
        self.replicas = strategy.num_replicas_in_sync
        from .distribute import worker
        self.worker_index, self.workers = worker(strategy)
        self.ema = config["train"]["ema_decay"] is not None
        self.threshold = config["inference"]["score_threshold"]
        with strategy.scope():
            self.model = build_model(config, batch_size=plan.micro)
            self.optimizer = make_optimizer(config["train"])
            if plan.precision == "fp16":
                self.optimizer = keras.optimizers.LossScaleOptimizer(self.optimizer)
            self.optimizer.build(self.model.trainable_variables)
            self.done = tf.Variable(0, dtype=tf.int64, name="epochs_done")
            # where the epoch in progress stands: micro-batches done, and its EpochSums
            self.in_epoch = tf.Variable(0, dtype=tf.int64, name="micro_batches_done_in_epoch")
            self.partial = tf.Variable(tf.zeros(EpochSums.SIZE, tf.float64), name="epoch_sums")
            # each replica sums its own frames' gradients; reading one outside the replicas sums them all
            self.accumulators = [tf.Variable(tf.zeros_like(v), trainable=False,
                                             synchronization=tf.VariableSynchronization.ON_READ,
                                             aggregation=tf.VariableAggregation.SUM)
                                 for v in self.model.trainable_variables]
        # Keras 3's model object gives tf.train.Checkpoint its trainable variables only: BatchNorm's moving
        # averages are listed explicitly, or a resumed run would restart them.
        self.checkpoint = tf.train.Checkpoint(model=self.model, optimizer=self.optimizer, epochs_done=self.done,
                                              statistics=[v.value for v in self.model.non_trainable_weights],
                                              in_epoch=self.in_epoch, partial=self.partial)
        self.manager = tf.train.CheckpointManager(self.checkpoint, plan.checkpoints, max_to_keep=2)
        self.checkpoint_every, self.since_save, self.last_save = plan.checkpoint_every, 0, time.perf_counter()
        self._val_frames = {}

    def resume(self, checkpoints):
        """The latest checkpoint in `checkpoints` (every worker resumes from the chief's) restored:
        where the run stands then ("after epoch 3, step 20 of epoch 4"), or None without one."""
        latest = tf.train.latest_checkpoint(str(checkpoints))
        if not latest:
            return None
        self.checkpoint.restore(latest).expect_partial()
        step = int(self.in_epoch.numpy())
        return f"after epoch {self.epochs_done}" + (f", step {step} of epoch {self.epochs_done + 1}" if step else "")

    @property
    def epochs_done(self):
        return int(self.done.numpy())

    def _replica_accumulate(self, batch, frozen):
        with tf.GradientTape() as tape:
            # frozen: BatchNorm normalises by its moving averages, as inference will (training=False)
            score, regression = self.model(batch, training=not frozen)
            loss, cls, reg = voxelnet_loss(score, regression, batch["labels"], batch["residuals"], self.config)
            scaled = self.optimizer.scale_loss(loss / (self.accum * self.replicas))
        grads = tape.gradient(scaled, self.model.trainable_variables)
        for acc, g in zip(self.accumulators, grads):
            acc.assign_add(tf.cast(g, acc.dtype))
        return tf.stack([loss, cls, reg]), score_counts(score, batch["labels"], self.threshold)

    @tf.function(reduce_retracing=True)
    def accumulate(self, batch, frozen):
        """Each replica's micro-batch: its gradients added to its accumulators; the losses averaged
        and the score counts summed over the replicas. `frozen`: BatchNorm on its moving averages."""
        losses, counts = self.strategy.run(self._replica_accumulate, args=(batch, frozen))
        return (self.strategy.reduce(tf.distribute.ReduceOp.MEAN, losses, axis=None),
                self.strategy.reduce(tf.distribute.ReduceOp.SUM, counts, axis=None))

    @tf.function
    def apply(self):
        """One optimizer step on the gradients summed over accumulation and replicas (clipped as
        one); returns their global norm before clipping."""
        grads = [acc.read_value() for acc in self.accumulators]
        norm = tf.linalg.global_norm([g / self.optimizer.dynamic_scale for g in grads]
                                     if self.precision == "fp16" else grads)
        self.optimizer.apply(grads, self.model.trainable_variables)
        for acc in self.accumulators:
            acc.assign(tf.zeros_like(acc))
        return norm

    def train_epoch(self, source, ids, epoch, lr, frozen):
        """One epoch (or the rest of one resumed mid-epoch): its history row's training columns."""
        self.optimizer.learning_rate.assign(lr)
        skip, sums = int(self.in_epoch.numpy()), EpochSums.from_vector(self.partial.numpy())
        step_frames = self.micro * self.replicas // self.workers          # frames per step on this worker
        order = epoch_order(len(ids), self.seed, epoch, True, step_frames, skip, self.worker_index, self.workers,
                            self.replicas > 1)
        steps = skip + math.ceil(len(order) / step_frames)
        bar = keras.utils.Progbar(steps, stateful_metrics=["loss", "cls", "reg"])
        start, pending = time.perf_counter() - sums.seconds, 0
        batches = self.strategy.distribute_datasets_from_function(
            lambda _: tf_dataset(source, ids, self.micro, epoch=epoch, order=order))
        for step, batch in enumerate(batches, skip + 1):
            losses, counts = (t.numpy() for t in self.accumulate(batch, frozen))
            if not np.all(np.isfinite(losses)):
                raise LossNotFinite(f"the loss became {losses[0]} at epoch {epoch}, step {step}; training stopped. "
                                    f"The last good checkpoint ({self.manager.latest_checkpoint or 'none yet'}) is kept.")
            sums.losses += losses
            sums.counts += counts
            pending += 1
            if pending == self.accum or step == steps:
                sums.grad_norm, sums.optimizer_steps = sums.grad_norm + float(self.apply()), sums.optimizer_steps + 1
                pending, self.since_save = 0, self.since_save + 1
                if self._step_checkpoint_due() and step < steps:      # the accumulators are empty here
                    sums.seconds = time.perf_counter() - start
                    self._save(sums.vector(), step)
            bar.update(step, [("loss", sums.losses[0] / step), ("cls", sums.losses[1] / step),
                              ("reg", sums.losses[2] / step)])
        sums.seconds = time.perf_counter() - start
        return {"steps": int(self.optimizer.iterations.numpy()), **sums.row(steps)}

    def _step_checkpoint_due(self):
        if self.checkpoint_every:
            return self.since_save >= self.checkpoint_every
        return time.perf_counter() - self.last_save >= CHECKPOINT_SECONDS

    def _save(self, partial, in_epoch):
        self.partial.assign(partial)
        self.in_epoch.assign(in_epoch)
        self.manager.save(checkpoint_number=int(self.optimizer.iterations.numpy()))
        self.last_save, self.since_save = time.perf_counter(), 0

    def end_epoch(self, epoch):
        """The epoch's checkpoint: the next run starts the next epoch."""
        self.done.assign(epoch)
        self._save(np.zeros(EpochSums.SIZE), 0)

    def averaged(self):
        """The moving average of the weights in the model, where the config keeps one (validation, saving)."""
        return averaged_weights(self.model, self.optimizer, self.ema)

    @tf.function(reduce_retracing=True)
    def _evaluate(self, batch):
        """Validation sees what inference sees (BatchNorm as the config's inference.batchnorm)."""
        score, regression = self.model(batch, training=False)
        losses = tf.stack(voxelnet_loss(score, regression, batch["labels"], batch["residuals"], self.config))
        return losses, score_counts(score, batch["labels"], self.threshold), score, regression

    def validate(self, source, ids):
        """Losses, score statistics, boxes per frame (before the cap) and the paper protocol's
        moderate BEV AP (R11, class-agnostic) of the detections at the config's threshold, on `ids`."""
        for f in ids:           # what validation needs of a val frame besides its voxels, read once a run
            if f not in self._val_frames:
                self._val_frames[f] = (source.data.calib(f), source.data.image_shape(f), source.data.labels(f))
        losses, counts, boxes, detections = [], np.zeros(4), [], []
        frames = iter([self._val_frames[f] for f in ids])
        for batch in tf_dataset(source, ids, self.micro):
            loss, count, score, regression = self._evaluate(batch)
            losses.append(loss.numpy())
            counts += count.numpy()
            for s_map, r_map in zip(score.numpy(), regression.numpy()):
                (calib, shape, _), kept = next(frames), {}
                lidar, scores = detect(s_map, r_map, source.anchors, self.config, counts=kept)
                boxes.append(kept["after_nms"])
                detections.append(kitti.Detections.project(lidar, scores, calib, shape).objects())
        val = np.mean(losses, 0)
        pos_score, neg_above = score_summary(counts)
        ap = evaluate_frames([self._val_frames[f][2] for f in ids], detections, "paper")["r11"]["All"]["bev"][1]
        return dict(zip(VALIDATION, (*val, pos_score, neg_above, float(np.mean(boxes)), ap)))
