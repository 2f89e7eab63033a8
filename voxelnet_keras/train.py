"""Train VoxelNet: SGD, the paper's step schedule, effective batch through gradient accumulation.

python -m voxelnet_keras.train --config paper --data-root R --split train [--val-split val]
    --out RUN [--epochs N] [--batch-size B] [--accum-steps A] [--no-augment]
    [--precision fp32|bf16|fp16] [--seed S]

Rerunning the same command with the same --out resumes after the last completed epoch.
"""
import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")

from kitti.io import write_text_atomic

HISTORY_FIELDS = ["epoch", "loss", "cls_loss", "reg_loss", "val_loss", "val_cls_loss", "val_reg_loss", "lr", "grad_norm", "seconds"]


def parse_args(argv=None):
    p = argparse.ArgumentParser(description="Train VoxelNet on a KITTI data root.")
    p.add_argument("--config", default="paper")
    p.add_argument("--data-root", required=True)
    p.add_argument("--split", default="train")
    p.add_argument("--val-split")
    p.add_argument("--out", required=True)
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", type=int, help="effective batch: frames per SGD step (default: the config's, 16)")
    p.add_argument("--accum-steps", type=int, help="micro-batches accumulated per SGD step (default: the batch size, "
                                                   "i.e. micro-batches of one frame)")
    p.add_argument("--no-augment", action="store_true")
    p.add_argument("--precision", choices=["fp32", "bf16", "fp16"], default="fp32")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--overwrite", action="store_true", help="start afresh in an --out made with another config")
    return p.parse_args(argv)


def learning_rate(train_cfg, epoch, epochs):
    """The paper's step schedule (2.2: 0.01 for epochs 1-30 of 35, then 0.001), stretched to a run of
    `epochs`: the drop comes after the same share of the run. `epoch` counts from 1."""
    drop = round(train_cfg["lr_drop_epoch"] * epochs / train_cfg["epochs"])
    return train_cfg["learning_rate"] if epoch <= drop else train_cfg["learning_rate_after_drop"]


def make_optimizer(keras, train_cfg):
    """SGD with momentum (the paper's), or Adam where a config asks for it (the demo's)."""
    if train_cfg.get("optimizer", "sgd") == "adam":
        return keras.optimizers.Adam(learning_rate=train_cfg["learning_rate"], global_clipnorm=train_cfg["clipnorm"])
    return keras.optimizers.SGD(learning_rate=train_cfg["learning_rate"], momentum=train_cfg["momentum"],
                                global_clipnorm=train_cfg["clipnorm"])


def batch_plan(train_cfg, batch_size, accum_steps):
    """(micro-batch, accumulation steps): the effective batch (default the config's, 16) split
    into `accum_steps` micro-batches (default: micro-batches of one frame)."""
    effective = batch_size or train_cfg["batch_size"]
    accum = accum_steps or effective
    if effective % accum:
        sys.exit(f"error: --batch-size {effective} is not a multiple of --accum-steps {accum}")
    return effective // accum, accum


def prepare_run_dir(out, run_record, overwrite):
    out = Path(out)
    record_path = out / "run.json"
    if record_path.is_file():
        old = json.loads(record_path.read_text())
        if old != run_record and not overwrite:
            sys.exit(f"error: {out} holds a run with other settings ({record_path}); "
                     "use another --out, or --overwrite to start afresh")
        if old != run_record:
            import shutil
            shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(record_path, json.dumps(run_record, indent=2))
    return out


def main(argv=None):
    args = parse_args(argv)
    import numpy as np
    from .backend import tf
    import keras

    from .config import load_config
    from .data import FrameSource, tf_dataset
    from .loss import voxelnet_loss
    from .model import build_model
    from .precision import set_precision
    from .runio import read_csv, save_weights_atomic, write_csv_atomic
    from .plots import plot_history

    config = load_config(args.config)
    train_cfg = dict(config["train"])
    epochs = args.epochs or train_cfg["epochs"]
    micro, accum = batch_plan(train_cfg, args.batch_size, args.accum_steps)
    record = {"config": config, "data_root": str(Path(args.data_root).resolve()), "split": args.split,
              "val_split": args.val_split, "micro_batch": micro, "accum_steps": accum,
              "augment": not args.no_augment, "precision": args.precision, "seed": args.seed}
    out = prepare_run_dir(args.out, record, args.overwrite)
    write_text_atomic(out / "config.json", json.dumps(config, indent=2))

    keras.utils.set_random_seed(args.seed)
    set_precision(args.precision)
    source = FrameSource(args.data_root, config, augment=not args.no_augment, seed=args.seed)
    ids = source.data.ids(args.split)
    val_source = FrameSource(args.data_root, config) if args.val_split else None
    val_ids = val_source.data.ids(args.val_split) if val_source else []

    model = build_model(config, batch_size=micro)
    optimizer = make_optimizer(keras, train_cfg)
    if args.precision == "fp16":
        optimizer = keras.optimizers.LossScaleOptimizer(optimizer)
    optimizer.build(model.trainable_variables)
    done = tf.Variable(0, dtype=tf.int64, name="epochs_done")
    checkpoint = tf.train.Checkpoint(model=model, optimizer=optimizer, epochs_done=done)
    manager = tf.train.CheckpointManager(checkpoint, out / "checkpoints", max_to_keep=2)
    if manager.latest_checkpoint:
        checkpoint.restore(manager.latest_checkpoint).expect_partial()
        print(f"resuming {out} after epoch {int(done.numpy())}")
    history = [row for row in read_csv(out / "history.csv") if int(row["epoch"]) <= int(done.numpy())]
    accumulators = [tf.Variable(tf.zeros_like(v), trainable=False) for v in model.trainable_variables]
    writer = tf.summary.create_file_writer(str(out / "tensorboard"))

    @tf.function(reduce_retracing=True)
    def accumulate(batch):
        with tf.GradientTape() as tape:
            score, regression = model(batch, training=True)
            loss, cls, reg = voxelnet_loss(score, regression, batch["labels"], batch["residuals"], config)
            scaled = optimizer.scale_loss(loss / accum)
        grads = tape.gradient(scaled, model.trainable_variables)
        for acc, g in zip(accumulators, grads):
            acc.assign_add(tf.cast(g, acc.dtype))
        return loss, cls, reg

    @tf.function
    def apply():
        """One optimizer step on the accumulated gradients; returns their global norm before clipping."""
        grads = list(accumulators)
        if args.precision == "fp16":
            grads = [g / optimizer.dynamic_scale for g in grads]
        norm = tf.linalg.global_norm(grads)
        optimizer.apply(list(accumulators), model.trainable_variables)
        for acc in accumulators:
            acc.assign(tf.zeros_like(acc))
        return norm

    @tf.function(reduce_retracing=True)
    def evaluate(batch):
        score, regression = model(batch, training=False)
        return voxelnet_loss(score, regression, batch["labels"], batch["residuals"], config)

    steps = math.ceil(len(ids) / micro)
    for epoch in range(int(done.numpy()) + 1, epochs + 1):
        lr = learning_rate(train_cfg, epoch, epochs)
        optimizer.learning_rate.assign(lr)
        print(f"Epoch {epoch}/{epochs} (lr {lr:g}, micro-batch {micro} x {accum} accumulated)")
        bar = keras.utils.Progbar(steps, stateful_metrics=["loss", "cls", "reg"])
        start, sums, pending, norms = time.perf_counter(), np.zeros(3), 0, []
        for step, batch in enumerate(tf_dataset(source, ids, micro, shuffle=True, epoch=epoch), 1):
            losses = np.array([float(v) for v in accumulate(batch)])
            if not np.all(np.isfinite(losses)):
                sys.exit(f"error: the loss became {losses[0]} at epoch {epoch}, step {step}; training stopped. "
                         f"The last good checkpoint (after epoch {int(done.numpy())}) is kept in {out}/checkpoints.")
            sums += losses
            pending += 1
            if pending == accum or step == steps:
                norms.append(float(apply()))
                pending = 0
            bar.update(step, [("loss", sums[0] / step), ("cls", sums[1] / step), ("reg", sums[2] / step)])
        row = {"epoch": epoch, "loss": sums[0] / steps, "cls_loss": sums[1] / steps, "reg_loss": sums[2] / steps,
               "lr": lr, "grad_norm": float(np.mean(norms))}
        if val_ids:
            val = np.mean([[float(v) for v in evaluate(b)] for b in tf_dataset(val_source, val_ids, micro)], 0)
            row.update(val_loss=val[0], val_cls_loss=val[1], val_reg_loss=val[2])
            print(f"  val_loss {val[0]:.4f}  val_cls {val[1]:.4f}  val_reg {val[2]:.4f}")
        row["seconds"] = round(time.perf_counter() - start, 1)
        history.append(row)
        with writer.as_default():
            for key in ("loss", "cls_loss", "reg_loss", "val_loss", "grad_norm"):
                if key in row:
                    tf.summary.scalar(key, row[key], step=epoch)
        save_weights_atomic(model, out / "voxelnet.weights.h5")
        write_csv_atomic(out / "history.csv", history, HISTORY_FIELDS)
        plot_history(history, out / "loss.png")
        done.assign(epoch)
        manager.save(checkpoint_number=epoch)
    print(f"weights: {out / 'voxelnet.weights.h5'}")


if __name__ == "__main__":
    main()
