"""Train VoxelNet: SGD, the paper's step schedule, effective batch through gradient accumulation.

python -m voxelnet_keras.train --config paper --data-root R --split train [--val-split val]
    --out RUN [--epochs N] [--batch-size B] [--accum-steps A] [--no-augment]
    [--precision auto|fp32|bf16|fp16] [--seed S] [--checkpoint-every N] [--strategy default|mirrored|multiworker]

Rerunning the same command with the same --out resumes from the last checkpoint: the end of an
epoch, or a step checkpoint inside one (the epoch's seeded order then skips the steps done).
"""
import json
import math
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")

from kitti.cli import command_parser, count, fail, out_folder, positive_int
from kitti.io import write_text_atomic
from kitti.runs import prepare_run_dir
from .config import PRECISIONS, check_batchnorm, load_config, training_precision

CHECKPOINT_SECONDS = 15 * 60      # default step-checkpoint interval: what a Colab disconnect may cost
HISTORY_FIELDS = ["epoch", "steps", "loss", "cls_loss", "reg_loss", "pos_score", "neg_above", "val_loss", "val_cls_loss",
                  "val_reg_loss", "val_pos_score", "val_neg_above", "val_boxes_per_frame", "val_bev_ap", "lr", "grad_norm",
                  "seconds"]


def parse_args(argv=None):
    p = command_parser(
        "python -m voxelnet_keras.train",
        "Train VoxelNet on a KITTI data root: the paper's recipe (SGD 0.01, then 0.001 for the last "
        "5/35 of the run, effective batch 16) unless the config says otherwise. Rerunning the same "
        "command with the same --out resumes from its last checkpoint.",
        "python -m voxelnet_keras.train --config paper --data-root data/kitti --split train --val-split val "
        "--out runs/voxelnet")
    p.add_argument("--config", default="paper", help="built-in config name (paper, small, demo, demo_fit) or a JSON file")
    p.add_argument("--data-root", required=True, help="KITTI root holding training/ and ImageSets/")
    p.add_argument("--split", default="train", help="ImageSets name or a file of frame ids to train on")
    p.add_argument("--val-split", help="frames to validate on after each epoch (losses, scores, boxes per frame, "
                                       "and moderate BEV AP R11 of the paper protocol)")
    p.add_argument("--val-every", type=positive_int, default=1, help="validate after every N-th epoch (and the last)")
    p.add_argument("--val-frames", type=count, default=0, metavar="N",
                   help="validate each epoch on N val frames, evenly spaced through the split (the same ones each "
                        "time), and on the whole split after the last epoch; 0: the whole split every time")
    p.add_argument("--out", type=out_folder, required=True, help="run folder: weights, checkpoints, history, figures")
    p.add_argument("--epochs", type=positive_int, help="epochs (default: the config's, 35 for the paper)")
    p.add_argument("--batch-size", type=positive_int, help="effective batch: frames per SGD step (default: the config's, 16)")
    p.add_argument("--accum-steps", type=positive_int, help="micro-batches accumulated per SGD step (default: the batch size, "
                                                   "i.e. micro-batches of one frame)")
    p.add_argument("--checkpoint-every", type=count, default=0, metavar="N",
                   help="also checkpoint every N optimizer steps inside an epoch (0: every 15 minutes of "
                        "training); rerunning the command resumes from the last one, mid-epoch")
    p.add_argument("--no-augment", action="store_true", help="train without the paper's data augmentation")
    p.add_argument("--precision", choices=PRECISIONS,
                   help="compute precision (default: the config's train.precision, auto in every built-in "
                        "config); auto: bf16 on a GPU that has it, fp16 with loss scaling on an older one; on a CPU "
                        "bf16 where it computes bf16 natively (AMX, AVX-512 BF16), else fp32")
    p.add_argument("--seed", type=int, default=0, help="seed of the weights, the frame order and the augmentation")
    p.add_argument("--overwrite", action="store_true", help="start afresh in an --out made with another config")
    p.add_argument("--strategy", choices=["default", "mirrored", "multiworker"], default="default",
                   help="tf.distribute: one device; MirroredStrategy over this machine's GPUs; or "
                        "MultiWorkerMirroredStrategy across the machines in TF_CONFIG. The effective batch "
                        "stays --batch-size: replicas x micro-batches x accumulation")
    p.add_argument("--cpu-replicas", type=count, default=0, metavar="N",
                   help="with --strategy mirrored and no GPU: mirror over N logical CPU devices (checks the "
                        "wiring; no faster)")
    return p.parse_args(argv)


def stretched(train_cfg, config_epoch, epochs):
    """An epoch of the config's run moved to the same share of a run of `epochs`."""
    return round(config_epoch * epochs / train_cfg["epochs"])


def learning_rate(train_cfg, epoch, epochs):
    """The paper's step schedule (2.2: 0.01 for epochs 1-30 of 35, then 0.001), stretched to a run of
    `epochs`: the drop comes after the same share of the run. `epoch` counts from 1."""
    drop = stretched(train_cfg, train_cfg["lr_drop_epoch"], epochs)
    return train_cfg["learning_rate"] if epoch <= drop else train_cfg["learning_rate_after_drop"]


def batchnorm_frozen(train_cfg, epoch, epochs):
    """Whether BatchNorm trains on its moving averages (frozen: no longer updated) in `epoch`:
    after `batchnorm_frozen_after_epoch`, stretched to a run of `epochs` as the rate drop is. A
    frame's own statistics make every box depend on the rest of the frame (docs/deviations.md); the frozen
    epochs teach the network the fixed normalisation that inference (`inference.batchnorm:
    moving`) then uses."""
    after = train_cfg["batchnorm_frozen_after_epoch"]
    return after is not None and epoch > stretched(train_cfg, after, epochs)


def make_optimizer(keras, train_cfg):
    """SGD with momentum (the paper's), or Adam / AdamW (decoupled weight decay) where a config asks."""
    name = train_cfg["optimizer"]
    if name == "adamw":
        return keras.optimizers.AdamW(learning_rate=train_cfg["learning_rate"], weight_decay=train_cfg["weight_decay"],
                                      global_clipnorm=train_cfg["clipnorm"])
    if name == "adam":
        return keras.optimizers.Adam(learning_rate=train_cfg["learning_rate"], global_clipnorm=train_cfg["clipnorm"])
    return keras.optimizers.SGD(learning_rate=train_cfg["learning_rate"], momentum=train_cfg["momentum"],
                                global_clipnorm=train_cfg["clipnorm"])


def batch_plan(train_cfg, batch_size, accum_steps, replicas=1):
    """(micro-batch, accumulation steps) of each replica: the effective batch (default the
    config's, 16) split over `replicas`, and each replica's share into `accum_steps`
    micro-batches (default: micro-batches of one frame)."""
    effective = batch_size or train_cfg["batch_size"]
    if effective % replicas:
        fail(f"--batch-size {effective} is not a multiple of the {replicas} replicas")
    per_replica = effective // replicas
    accum = accum_steps or per_replica
    if per_replica % accum:
        fail(f"--batch-size {effective} over {replicas} replica(s) is not a multiple of --accum-steps {accum}")
    return per_replica // accum, accum


def check_frames(data, split):
    """The split's ids, each with readable velodyne, image_2, calib and label_2 files, or the
    first that is missing or malformed named (before a run writes anything, and before hours of
    training: a bad file found by the input pipeline mid-epoch would stop the run there)."""
    ids = data.ids(split)
    if not ids:
        raise ValueError(f"split {split!r} of {data.root} lists no frames")
    for frame in ids:
        data.check_frame(frame)
    return ids


def val_subset_ids(ids, n):
    """`n` of the val ids, evenly spaced through the split (all of them for n = 0 or n >= len)."""
    if not n or n >= len(ids):
        return list(ids)
    return [ids[i] for i in sorted({int(round(k)) for k in np.linspace(0, len(ids) - 1, n)})]


def score_counts(score_logits, labels, threshold):
    """(sum of the positives' probabilities, positives, negatives at or above `threshold`,
    negatives): what says whether the score head is learning, summed over a micro-batch."""
    from .backend import tf
    p = tf.reshape(tf.sigmoid(tf.cast(score_logits, tf.float32)), tf.shape(labels))
    pos, neg = labels == 1, labels == 0
    count = lambda mask: tf.reduce_sum(tf.cast(mask, tf.float32))
    return tf.stack([tf.reduce_sum(tf.where(pos, p, 0.0)), count(pos), count(neg & (p >= threshold)), count(neg)])


def score_summary(counts):
    """Mean positive probability and share of negatives above the threshold from summed counts."""
    return counts[0] / max(counts[1], 1), counts[2] / max(counts[3], 1)


def main(argv=None):
    args = parse_args(argv)
    if args.cpu_replicas:
        if "voxelnet_keras.backend" in sys.modules:
            fail("--cpu-replicas must be set before TensorFlow starts: run it as its own command")
        os.environ["VOXELNET_CPU_DEVICES"] = str(args.cpu_replicas)
    from .data import FrameSource, epoch_order, tf_dataset

    try:            # everything is checked before anything is written to --out, and before TensorFlow loads
        config = load_config(args.config)
        check_batchnorm(config)
        precision = training_precision(config, args.precision)
        source = FrameSource(args.data_root, config, augment=not args.no_augment, seed=args.seed)
        ids = check_frames(source.data, args.split)
        val_source = FrameSource(args.data_root, config) if args.val_split else None
        val_ids = check_frames(val_source.data, args.val_split) if val_source else []
    except (FileNotFoundError, ValueError) as err:         # KittiFormatError is a ValueError
        fail(err)
    from .backend import tf
    import keras

    from .distribute import is_chief, make_strategy, worker
    from .loss import voxelnet_loss
    from kitti.eval import evaluate_frames
    from .model import build_model
    from .postprocess import detect, to_kitti_objects
    from .precision import set_precision
    from kitti.io import read_csv, write_csv_atomic
    from .runio import save_weights_atomic
    from .plots import plot_history

    precision = set_precision(precision)
    try:
        strategy = make_strategy(args.strategy)
    except ValueError as err:
        fail(err)
    replicas = strategy.num_replicas_in_sync
    worker_index, workers = worker(strategy)
    chief = is_chief(strategy)
    train_cfg = dict(config["train"])
    epochs = args.epochs or train_cfg["epochs"]
    micro, accum = batch_plan(train_cfg, args.batch_size, args.accum_steps, replicas)
    record = {"config": config, "data_root": str(Path(args.data_root).resolve()), "split": args.split,
              "val_split": args.val_split, "micro_batch": micro, "accum_steps": accum, "replicas": replicas,
              "augment": not args.no_augment, "precision": precision, "seed": args.seed, "epochs": epochs}
    # the chief writes the run folder; another worker keeps its (never kept) checkpoints beside it
    out = (prepare_run_dir(args.out, record, args.overwrite, reset=shutil.rmtree, free=("epochs",)) if chief
           else Path(args.out))
    if chief:
        write_text_atomic(out / "config.json", json.dumps(config, indent=2))

    keras.utils.set_random_seed(args.seed)

    with strategy.scope():
        model = build_model(config, batch_size=micro)
        optimizer = make_optimizer(keras, train_cfg)
        if precision == "fp16":
            optimizer = keras.optimizers.LossScaleOptimizer(optimizer)
        optimizer.build(model.trainable_variables)
        done = tf.Variable(0, dtype=tf.int64, name="epochs_done")
        # Where the epoch in progress stands: steps done, and the sums its history row needs
        # (losses 3, score counts 4, gradient norms and their count 2, seconds 1).
        in_epoch = tf.Variable(0, dtype=tf.int64, name="micro_batches_done_in_epoch")
        partial = tf.Variable(tf.zeros(10, tf.float64), name="epoch_sums")
        # Each replica sums its own frames' gradients; reading one outside the replicas sums them all.
        accumulators = [tf.Variable(tf.zeros_like(v), trainable=False, synchronization=tf.VariableSynchronization.ON_READ,
                                    aggregation=tf.VariableAggregation.SUM) for v in model.trainable_variables]
    # Keras 3's model object gives tf.train.Checkpoint its trainable variables only: BatchNorm's moving
    # averages are listed explicitly, or a resumed run would restart them.
    checkpoint = tf.train.Checkpoint(model=model, statistics=[v.value for v in model.non_trainable_weights],
                                     optimizer=optimizer, epochs_done=done, in_epoch=in_epoch, partial=partial)
    manager = tf.train.CheckpointManager(checkpoint, out / ("checkpoints" if chief else f".checkpoints-worker{worker_index}"),
                                         max_to_keep=2)
    restore = tf.train.latest_checkpoint(str(out / "checkpoints"))   # every worker resumes from the chief's
    if restore:
        checkpoint.restore(restore).expect_partial()
        where = f", step {int(in_epoch.numpy())} of epoch {int(done.numpy()) + 1}" if int(in_epoch.numpy()) else ""
        print(f"resuming {out} after epoch {int(done.numpy())}{where}")
    history = [row for row in read_csv(out / "history.csv") if int(row["epoch"]) <= int(done.numpy())]
    writer = tf.summary.create_file_writer(str(out / "tensorboard")) if chief else tf.summary.create_noop_writer()

    threshold = config["inference"]["score_threshold"]

    def replica_accumulate(batch, frozen):
        with tf.GradientTape() as tape:
            # frozen: BatchNorm normalises by its moving averages, as inference will (training=False)
            score, regression = model(batch, training=not frozen)
            loss, cls, reg = voxelnet_loss(score, regression, batch["labels"], batch["residuals"], config)
            scaled = optimizer.scale_loss(loss / (accum * replicas))
        grads = tape.gradient(scaled, model.trainable_variables)
        for acc, g in zip(accumulators, grads):
            acc.assign_add(tf.cast(g, acc.dtype))
        return tf.stack([loss, cls, reg]), score_counts(score, batch["labels"], threshold)

    @tf.function(reduce_retracing=True)
    def accumulate(batch, frozen):
        """Each replica's micro-batch: its gradients added to its accumulators; the losses averaged
        and the score counts summed over the replicas. `frozen`: BatchNorm on its moving averages."""
        losses, counts = strategy.run(replica_accumulate, args=(batch, frozen))
        return (strategy.reduce(tf.distribute.ReduceOp.MEAN, losses, axis=None),
                strategy.reduce(tf.distribute.ReduceOp.SUM, counts, axis=None))

    @tf.function
    def apply():
        """One optimizer step on the gradients summed over accumulation and replicas (clipped as
        one); returns their global norm before clipping."""
        grads = [acc.read_value() for acc in accumulators]
        norm = tf.linalg.global_norm([g / optimizer.dynamic_scale for g in grads] if precision == "fp16" else grads)
        optimizer.apply(grads, model.trainable_variables)
        for acc in accumulators:
            acc.assign(tf.zeros_like(acc))
        return norm

    @tf.function(reduce_retracing=True)
    def evaluate(batch):
        """Validation sees what inference sees (BatchNorm as the config's inference.batchnorm)."""
        score, regression = model(batch, training=False)
        losses = tf.stack(voxelnet_loss(score, regression, batch["labels"], batch["residuals"], config))
        return losses, score_counts(score, batch["labels"], threshold), score, regression

    # what validation needs of each val frame besides its voxels, read once for the whole run
    val_frames = {f: (val_source.data.calib(f), val_source.data.image_shape(f), val_source.data.labels(f))
                  for f in val_ids}
    val_subset = val_subset_ids(val_ids, args.val_frames)

    def validate(ids):
        """Losses, score statistics, boxes per frame (before the cap) and the paper protocol's
        moderate BEV AP (R11, class-agnostic) of the detections at the config's threshold, on `ids`."""
        losses, val_counts, boxes, detections = [], np.zeros(4), [], []
        frames = iter([val_frames[f] for f in ids])
        for batch in tf_dataset(val_source, ids, micro):
            loss, count, score, regression = evaluate(batch)
            losses.append(loss.numpy())
            val_counts += count.numpy()
            for s_map, r_map in zip(score.numpy(), regression.numpy()):
                (calib, shape, _), kept = next(frames), {}
                lidar, scores = detect(s_map, r_map, val_source.anchors, config, counts=kept)
                boxes.append(kept["after_nms"])
                detections.append(to_kitti_objects(lidar, scores, calib, shape))
        val = np.mean(losses, 0)
        pos_score, neg_above = score_summary(val_counts)
        ap = evaluate_frames([val_frames[f][2] for f in ids], detections, "paper")["r11"]["All"]["bev"][1]
        return {"val_loss": val[0], "val_cls_loss": val[1], "val_reg_loss": val[2], "val_pos_score": pos_score,
                "val_neg_above": neg_above, "val_boxes_per_frame": float(np.mean(boxes)), "val_bev_ap": ap}

    step_frames = micro * replicas // workers                          # frames per step on this worker
    last_save = time.perf_counter()
    for epoch in range(int(done.numpy()) + 1, epochs + 1):
        lr = learning_rate(train_cfg, epoch, epochs)
        optimizer.learning_rate.assign(lr)
        frozen = batchnorm_frozen(train_cfg, epoch, epochs)
        print(f"Epoch {epoch}/{epochs} (lr {lr:g}, {replicas} replica(s) x micro-batch {micro} x {accum} accumulated"
              f"{', BatchNorm frozen' if frozen else ''})")
        skip, saved = int(in_epoch.numpy()), partial.numpy()
        order = epoch_order(len(ids), args.seed, epoch, True, step_frames, skip, worker_index, workers, replicas > 1)
        steps = skip + math.ceil(len(order) / step_frames)
        bar = keras.utils.Progbar(steps, stateful_metrics=["loss", "cls", "reg"])
        sums, counts, norm_sum, n_norms = saved[:3].copy(), saved[3:7].copy(), saved[7], int(saved[8])
        start, pending, since_save = time.perf_counter() - saved[9], 0, 0
        batches = strategy.distribute_datasets_from_function(
            lambda _: tf_dataset(source, ids, micro, epoch=epoch, order=order))
        for step, batch in enumerate(batches, skip + 1):
            losses, batch_counts = (t.numpy() for t in accumulate(batch, frozen))
            if not np.all(np.isfinite(losses)):
                sys.exit(f"error: the loss became {losses[0]} at epoch {epoch}, step {step}; training stopped. "
                         f"The last good checkpoint ({manager.latest_checkpoint or 'none yet'}) is kept.")
            sums += losses
            counts += batch_counts
            pending += 1
            if pending == accum or step == steps:
                norm_sum, n_norms = norm_sum + float(apply()), n_norms + 1
                pending, since_save = 0, since_save + 1
                due = (since_save >= args.checkpoint_every if args.checkpoint_every
                       else time.perf_counter() - last_save >= CHECKPOINT_SECONDS)
                if due and step < steps:          # a step checkpoint: the accumulators are empty here
                    partial.assign(np.concatenate([sums, counts, [norm_sum, n_norms, time.perf_counter() - start]]))
                    in_epoch.assign(step)
                    manager.save(checkpoint_number=int(optimizer.iterations.numpy()))
                    last_save, since_save = time.perf_counter(), 0
            bar.update(step, [("loss", sums[0] / step), ("cls", sums[1] / step), ("reg", sums[2] / step)])
        pos_score, neg_above = score_summary(counts)
        row = {"epoch": epoch, "steps": int(optimizer.iterations.numpy()), "loss": sums[0] / steps,
               "cls_loss": sums[1] / steps, "reg_loss": sums[2] / steps, "pos_score": pos_score, "neg_above": neg_above,
               "lr": lr, "grad_norm": norm_sum / max(n_norms, 1)}
        print(f"  positives' mean score {pos_score:.3f}, negatives above {threshold:g}: {100 * neg_above:.3f}%")
        if chief and val_ids and (epoch % args.val_every == 0 or epoch == epochs):
            row.update(validate(val_ids if epoch == epochs else val_subset))
            print(f"  val_loss {row['val_loss']:.4f}  val_cls {row['val_cls_loss']:.4f}  val_reg {row['val_reg_loss']:.4f}"
                  f"  val positives' mean score {row['val_pos_score']:.3f}, negatives above {threshold:g}: "
                  f"{100 * row['val_neg_above']:.3f}%, boxes per frame {row['val_boxes_per_frame']:.1f} (before the cap),"
                  f" moderate BEV AP {row['val_bev_ap']:.2f}")
        row["seconds"] = round(time.perf_counter() - start, 1)
        history.append(row)
        with writer.as_default():
            for key in ("loss", "cls_loss", "reg_loss", "pos_score", "neg_above", "val_loss", "val_boxes_per_frame",
                        "val_bev_ap", "grad_norm"):
                if key in row:
                    tf.summary.scalar(key, row[key], step=epoch)
        if chief:
            save_weights_atomic(model, out / "voxelnet.weights.h5")
            write_csv_atomic(out / "history.csv", history, HISTORY_FIELDS)
            plot_history(history, out / "loss.png")
        done.assign(epoch)
        in_epoch.assign(0)
        partial.assign(tf.zeros_like(partial))
        manager.save(checkpoint_number=int(optimizer.iterations.numpy()))
        last_save = time.perf_counter()
    if not chief:
        shutil.rmtree(manager.directory, ignore_errors=True)
    # the same on every worker when the replicas are in sync
    print(f"weights checksum {sum(float(np.abs(v.numpy()).sum()) for v in model.trainable_weights):.10g}")
    print(f"weights: {out / 'voxelnet.weights.h5'}")


if __name__ == "__main__":
    main()
