"""Train VoxelNet: SGD, the paper's step schedule, effective batch through gradient accumulation.

python -m voxelnet_keras.train --config paper --data-root R --split train [--val-split val]
    --out RUN [--epochs N] [--batch-size B] [--accum-steps A] [--no-augment]
    [--precision auto|fp32|bf16|fp16] [--seed S] [--checkpoint-every N] [--strategy default|mirrored|multiworker]

Rerunning the same command with the same --out resumes from the last checkpoint: the end of an
epoch, or a step checkpoint inside one (the epoch's seeded order then skips the steps done).
"""
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")

from kitti.cli import PRECISION_AUTO, command_parser, count, fail, out_folder, positive_int, random_seed
from kitti.io import write_text_atomic
from kitti.runs import prepare_run_dir
from .config import PRECISIONS, load_config, training_precision
from .distribute import STRATEGIES, check_strategy
from .history import COLUMNS, TENSORBOARD
from .runio import WEIGHTS_NAME, save_weights_atomic

# loss.png is redrawn after an epoch when its last drawing is older than this, and after the last
# epoch: an epoch of KITTI takes hours, but 50 epochs of six frames spent a fifth of their time drawing
PLOT_SECONDS = 30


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
                        f"config); {PRECISION_AUTO}")
    p.add_argument("--seed", type=random_seed, default=0, help="seed of the weights, the frame order and the augmentation")
    p.add_argument("--overwrite", action="store_true", help="start afresh in an --out made with another config")
    p.add_argument("--strategy", choices=STRATEGIES, default="default",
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


def batch_plan(train_cfg, batch_size, accum_steps, replicas=1):
    """(micro-batch, accumulation steps) of each replica: the effective batch (default the
    config's, 16) split over `replicas`, and each replica's share into `accum_steps`
    micro-batches (default: micro-batches of one frame)."""
    effective = batch_size or train_cfg["batch_size"]
    if effective % replicas:
        raise ValueError(f"--batch-size {effective} is not a multiple of the {replicas} replicas")
    per_replica = effective // replicas
    accum = accum_steps or per_replica
    if per_replica % accum:
        raise ValueError(f"--batch-size {effective} over {replicas} replica(s) is not a multiple of --accum-steps {accum}")
    return per_replica // accum, accum


def check_frames(data, split):
    """The split's ids, each with readable velodyne, image_2, calib and label_2 files, or the
    first that is missing or malformed named (before a run writes anything, and before hours of
    training: a bad file found by the input pipeline mid-epoch would stop the run there)."""
    ids = data.ids(split)
    for frame in ids:
        data.check_frame(frame)
    return ids


def val_subset_ids(ids, n):
    """`n` of the val ids, evenly spaced through the split (all of them for n = 0 or n >= len)."""
    if not n or n >= len(ids):
        return list(ids)
    return [ids[i] for i in sorted({int(round(k)) for k in np.linspace(0, len(ids) - 1, n)})]


def main(argv=None):
    args = parse_args(argv)
    if args.cpu_replicas:
        from .backend import use_cpu_devices
        try:
            use_cpu_devices(args.cpu_replicas)
        except RuntimeError as err:
            fail(err)
    from .data import FrameSource

    try:            # everything is checked before anything is written to --out, and before TensorFlow loads
        config = load_config(args.config)
        precision = training_precision(config, args.precision)
        check_strategy(args.strategy)
        batch_plan(config["train"], args.batch_size, args.accum_steps)      # on one replica: what fails there fails on more
        source = FrameSource(args.data_root, config, augment=not args.no_augment, seed=args.seed)
        ids = check_frames(source.data, args.split)
        source.fill_bank(ids)
        if report := source.bank_report():
            print(report)
        val_source = FrameSource(args.data_root, config) if args.val_split else None
        val_ids = check_frames(val_source.data, args.val_split) if val_source else []
    except (FileNotFoundError, ValueError) as err:         # KittiFormatError is a ValueError
        fail(err)
    import keras

    from .distribute import is_chief, make_strategy, worker
    from .precision import set_precision
    from .trainer import LossNotFinite, Trainer, TrainPlan

    precision = set_precision(precision)
    try:
        strategy = make_strategy(args.strategy)
    except ValueError as err:
        fail(err)
    chief, (worker_index, _) = is_chief(strategy), worker(strategy)
    train_cfg = config["train"]
    epochs = args.epochs or train_cfg["epochs"]
    try:
        micro, accum = batch_plan(train_cfg, args.batch_size, args.accum_steps, strategy.num_replicas_in_sync)
        record = {"config": config, "data_root": str(Path(args.data_root).resolve()), "split": args.split,
                  "val_split": args.val_split, "micro_batch": micro, "accum_steps": accum,
                  "replicas": strategy.num_replicas_in_sync, "augment": not args.no_augment, "precision": precision,
                  "seed": args.seed, "epochs": epochs}
        # the chief writes the run folder; another worker keeps its (never kept) checkpoints beside it
        out = (prepare_run_dir(args.out, record, args.overwrite, reset=shutil.rmtree, free=("epochs",)) if chief
               else Path(args.out))
    except ValueError as err:
        fail(err)
    if chief:
        write_text_atomic(out / "config.json", json.dumps(config, indent=2))
    keras.utils.set_random_seed(args.seed)
    plan = TrainPlan(precision, micro, accum, args.seed, checkpoint_every=args.checkpoint_every,
                     checkpoints=out / ("checkpoints" if chief else f".checkpoints-worker{worker_index}"))
    trainer = Trainer(config, strategy, plan)
    if where := trainer.resume(out / "checkpoints"):        # every worker resumes from the chief's
        print(f"resuming {out} {where}")
    try:
        run_epochs(trainer, args, source, ids, val_source, val_ids, epochs, out, chief)
    except LossNotFinite as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(1)
    if not chief:
        shutil.rmtree(trainer.manager.directory, ignore_errors=True)
    # the same on every worker when the replicas are in sync
    print(f"weights checksum {sum(float(np.abs(v.numpy()).sum()) for v in trainer.model.trainable_weights):.10g}")
    print(f"weights: {out / WEIGHTS_NAME}")


def run_epochs(trainer, args, source, ids, val_source, val_ids, epochs, out, chief):
    """The training loop: each epoch trained (or finished, when resumed inside it), validated on the
    moving average of the weights where the config keeps one, written (weights, history, figure,
    TensorBoard) and checkpointed."""
    from kitti.io import read_csv, write_csv_atomic
    from .backend import tf
    from .plots import plot_history
    train_cfg, threshold = trainer.config["train"], trainer.threshold
    history = [row for row in read_csv(out / "history.csv") if int(row["epoch"]) <= trainer.epochs_done]
    writer = tf.summary.create_file_writer(str(out / "tensorboard")) if chief else tf.summary.create_noop_writer()
    val_subset = val_subset_ids(val_ids, args.val_frames)
    drawn = float("-inf")                     # when loss.png was last drawn
    for epoch in range(trainer.epochs_done + 1, epochs + 1):
        lr, frozen = learning_rate(train_cfg, epoch, epochs), batchnorm_frozen(train_cfg, epoch, epochs)
        print(f"Epoch {epoch}/{epochs} (lr {lr:g}, {trainer.replicas} replica(s) x micro-batch {trainer.micro} x "
              f"{trainer.accum} accumulated{', BatchNorm frozen' if frozen else ''})")
        row = {"epoch": epoch, **trainer.train_epoch(source, ids, epoch, lr, frozen), "lr": lr}
        print(f"  positives' mean score {row['pos_score']:.3f}, negatives above {threshold:g}: "
              f"{100 * row['neg_above']:.3f}%")
        validated = chief and val_ids and (epoch % args.val_every == 0 or epoch == epochs)
        if chief:
            with trainer.averaged():        # validation scores, and inference runs on, the moving average
                if validated:
                    row.update(trainer.validate(val_source, val_ids if epoch == epochs else val_subset))
                save_weights_atomic(trainer.model, out / WEIGHTS_NAME)
        if validated:
            print(f"  val_loss {row['val_loss']:.4f}  val_cls {row['val_cls_loss']:.4f}  val_reg {row['val_reg_loss']:.4f}"
                  f"  val positives' mean score {row['val_pos_score']:.3f}, negatives above {threshold:g}: "
                  f"{100 * row['val_neg_above']:.3f}%, boxes per frame {row['val_boxes_per_frame']:.1f} (before the cap),"
                  f" moderate BEV AP {row['val_bev_ap']:.2f}")
        history.append(row)
        with writer.as_default():
            for key in TENSORBOARD & row.keys():
                tf.summary.scalar(key, row[key], step=epoch)
        if chief:
            write_csv_atomic(out / "history.csv", history, COLUMNS)
            if epoch == epochs or time.perf_counter() - drawn >= PLOT_SECONDS:
                plot_history(history, out / "loss.png")
                drawn = time.perf_counter()
        trainer.end_epoch(epoch)


if __name__ == "__main__":
    main()
