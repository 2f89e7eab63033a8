"""Train the classifier exactly as the paper: presizing, lr_find, two-stage fit_one_cycle.

python -m resnet_fastai.train --crops CROPS --out RUN [--arch resnet101] [--no-pretrained]
    [--stage1-epochs 60] [--stage1-lr 3e-3|auto] [--stage2-epochs 100] [--stage2-lr 1e-6:1e-5|auto]
    [--batch-size 32] [--seed 42] [--precision auto|fp32|bf16|fp16]

On several GPUs (or machines): `torchrun --nproc_per_node N -m resnet_fastai.train ...` (or
`accelerate launch -m resnet_fastai.train ...`): torch DDP through fastai (distributed.py).
"""
import json
import time
import warnings
from pathlib import Path

from kitti.cli import PRECISION_AUTO, command_parser, count, fail, out_folder, positive_int, random_seed
from kitti.io import write_atomic, write_csv_atomic, write_text_atomic
from kitti.memory import keep_freed_memory
from kitti.runs import prepare_run_dir

from . import ARCH_NAMES, WEIGHTS_NAME
from .distributed import broadcast_from_rank0, ddp, is_rank0, on_rank0_alone, start_processes, world

# torch's notice about its own torch.jit.script, raised at fastai's import: not this command's to show
warnings.filterwarnings("ignore", "`torch.jit.script` is deprecated", FutureWarning)

PAPER_STAGE1_LR, PAPER_STAGE2_LR = "3e-3", "1e-6:1e-5"


def parse_lr(text, name):
    if text == "auto":
        return "auto"
    try:
        if ":" in text:
            lo, hi = (float(v) for v in text.split(":"))
            return slice(lo, hi)
        return float(text)
    except ValueError:
        fail(f"{name} {text!r}: expected a number, LOW:HIGH, or auto")


def parse_args(argv=None):
    p = command_parser("python -m resnet_fastai.train",
                       "Train the crop classifier as the paper does: Resize(460), aug_transforms(size=224), "
                       "lr_find, fit_one_cycle frozen (stage 1), then unfrozen with discriminative rates "
                       "(stage 2). Rerunning the same command with the same --out resumes after the last epoch.",
                       "python -m resnet_fastai.train --crops data/crops --out runs/classifier")
    p.add_argument("--crops", required=True, help="ImageNet-style folder: one subfolder per class")
    p.add_argument("--out", type=out_folder, required=True, help="run folder: weights, checkpoint, metrics, figures")
    p.add_argument("--arch", default="resnet101", choices=ARCH_NAMES,
                   help="torchvision ResNet (paper: resnet101)")
    p.add_argument("--no-pretrained", action="store_true", help="random initialisation (no ImageNet download)")
    p.add_argument("--pretrained-weights", help="a local torchvision state dict of --arch to start from")
    p.add_argument("--stage1-epochs", type=count, default=60, help="frozen stage (paper: 60)")
    p.add_argument("--stage1-lr", default=PAPER_STAGE1_LR, help="a rate, LOW:HIGH, or auto (lr_find's suggestion)")
    p.add_argument("--stage2-epochs", type=count, default=100, help="unfrozen stage (paper: 100)")
    p.add_argument("--stage2-lr", default=PAPER_STAGE2_LR, help="a rate, LOW:HIGH (discriminative), or auto")
    p.add_argument("--batch-size", type=positive_int, default=32, help="images per step")
    p.add_argument("--seed", type=random_seed, default=42, help="seed of the split, the weights and the augmentation")
    p.add_argument("--reproducible", action="store_true",
                   help="deterministic cuDNN (fastai's set_seed(reproducible=True)); slower on a GPU")
    p.add_argument("--workers", type=count, help="DataLoader worker processes (default: fastai's, one per CPU core)")
    p.add_argument("--precision", choices=["fp32", "bf16", "fp16", "auto"], default="auto",
                   help=f"mixed precision to train in; {PRECISION_AUTO}")
    p.add_argument("--presize", type=positive_int, default=460, help="item resize (paper: 460)")
    p.add_argument("--size", type=positive_int, default=224, help="final crop after augmentation (paper: 224)")
    p.add_argument("--lr-find-iters", type=positive_int, default=100, help="mini-batches of each lr_find (fastai: 100)")
    p.add_argument("--overwrite", action="store_true", help="start afresh in an --out made with other settings")
    return p.parse_args(argv)


def build_learner(args, dls):
    import torch
    from fastai.vision.all import F1Score, Precision, Recall, accuracy, vision_learner
    from .recipe import ARCHS
    arch = ARCHS[args.arch]
    metrics = [accuracy, Precision(average="macro"), Recall(average="macro"), F1Score(average="macro")]
    learner_args = dict(metrics=metrics, path=args.out)  # lr_find's temporary weights go in the run, not the cwd
    pretrained = not args.no_pretrained
    if args.pretrained_weights:
        learn = vision_learner(dls, arch, pretrained=False, **learner_args)
        body_source = arch()
        body_source.load_state_dict(torch.load(args.pretrained_weights, map_location="cpu", weights_only=True))
        body = torch.nn.Sequential(*list(body_source.children())[:-2])
        learn.model[0].load_state_dict(body.state_dict())
        learn.freeze()
        return learn
    try:
        learn = vision_learner(dls, arch, pretrained=pretrained, **learner_args)
    except Exception as err:  # urllib / torch.hub errors when offline
        if not pretrained:
            raise
        fail(f"could not download the ImageNet weights of {args.arch} ({type(err).__name__}: {err}). "
                 "Connect to the internet, or pass --pretrained-weights FILE (a torchvision state dict), "
                 "or train from scratch with --no-pretrained.")
    return learn


def set_precision(learn, precision):
    if precision == "fp16":
        learn.to_fp16()
    elif precision == "bf16":
        learn.to_bf16()


def run_lr_find(learn, out, stage, iterations):
    """lr_find's curve (saved) and its valley suggestion; None, with a note, when the loss diverged
    before fastai had enough points to suggest one (a tiny set, few iterations). Under DDP it runs
    on rank 0 alone (fastai stops it on each process's own loss, which would leave the others
    waiting in an all-reduce) and every process takes its suggestion."""
    from .plots import save_current_figure

    def find():
        try:
            valley = float(learn.lr_find(num_it=iterations, show_plot=True).valley)
        except IndexError:
            valley = None
            learn.recorder.plot_lr_find()
            print(f"note: lr_find ({stage}) stopped after {len(learn.recorder.losses)} iterations, too few to "
                  "suggest a rate; the curve is saved, the stage uses its given rate")
        save_current_figure(out / f"lr_find_{stage}.png",
                            f"lr_find, {stage} (paper Fig. 3.{2 if stage == 'stage1' else 5})")
        return valley

    return {"valley": on_rank0_alone(find)}


def plain(value):
    """fastai's optimizer state with numpy scalars and fastcore lists turned into Python ones."""
    import numpy as np
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)) or type(value).__name__ == "L":
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


class EpochCheckpoint:
    """After every epoch: model, optimizer, stage, epoch, history and schedule so far, as one
    tensors-and-numbers file (loadable with torch.load(weights_only=True)), written atomically."""

    def __init__(self, out):
        self.path = Path(out) / "checkpoint.pth"

    def load(self):
        import torch
        return torch.load(self.path, map_location="cpu", weights_only=True) if self.path.is_file() else None

    def save(self, learn, state):
        """Rank 0 writes (every process holds the same weights under DDP)."""
        import torch
        if not is_rank0():
            return
        opt = learn.opt.state_dict()
        plain_opt = plain({"state": list(opt["state"]), "hypers": list(opt["hypers"])})
        checkpoint = {**state, "model": learn.model.state_dict(), "opt": plain_opt}
        write_atomic(self.path, lambda tmp: torch.save(checkpoint, tmp))


def history_callback(checkpoint, state, start_epoch):
    """A fastai callback that records each finished epoch's row and schedule, then checkpoints."""
    from fastai.callback.core import Callback

    class Record(Callback):
        order = 90                                  # after the Recorder has logged the epoch

        def after_batch(self):
            if self.training:
                hypers = self.opt.hypers[-1]
                state["schedule"].append({"iteration": len(state["schedule"]), "lr": float(hypers["lr"]),
                                          "mom": float(hypers["mom"])})

        def after_epoch(self):
            if self.epoch < start_epoch:
                return
            names = list(self.recorder.metric_names[1:-1])
            state["history"].append(dict(epoch=self.epoch + 1, **dict(zip(names, map(float, self.recorder.values[-1])))))
            state["epochs_done"] = self.epoch + 1
            checkpoint.save(self.learn, state)

    return Record()


def fit_stage(learn, stage, epochs, lr, state, checkpoint, out):
    """fit_one_cycle with momentum 0.95 -> 0.85 -> 0.95, from the checkpoint's epoch; writes the
    history and the schedule as they ran."""
    from .plots import plot_history, plot_schedule
    start = state["epochs_done"]
    if start < epochs:
        with ddp(learn):
            learn.fit_one_cycle(epochs, lr, moms=(0.95, 0.85, 0.95), start_epoch=start,
                                cbs=[history_callback(checkpoint, state, start)])
    if not is_rank0():
        return
    write_csv_atomic(out / f"history_{stage}.csv", state["history"])
    write_csv_atomic(out / f"schedule_{stage}.csv", state["schedule"])
    plot_history(state["history"], out / f"loss_{stage}.png", stage)
    plot_schedule(state["schedule"], out / f"schedule_{stage}.png", stage)


def evaluate(learn):
    """Validation confusion matrix and metrics, and inference milliseconds per image."""
    from .metrics import classification_metrics, confusion_matrix
    start = time.perf_counter()
    probs, targets = learn.get_preds(ds_idx=1)
    ms = 1000 * (time.perf_counter() - start) / max(len(targets), 1)
    classes = list(learn.dls.vocab)
    cm = confusion_matrix(targets.numpy(), probs.argmax(1).numpy(), len(classes))
    return cm, classification_metrics(cm, classes), ms


def save_classifier(learn, args, out):
    import torch
    weights = {k: v.float() if v.is_floating_point() else v for k, v in learn.model.state_dict().items()}
    write_atomic(out / WEIGHTS_NAME, lambda tmp: torch.save(weights, tmp))
    meta = {"arch": args.arch, "classes": list(learn.dls.vocab), "presize": args.presize, "size": args.size,
            "normalize": {"mean": [0.485, 0.456, 0.406], "std": [0.229, 0.224, 0.225]}}
    write_text_atomic(out / "classifier.json", json.dumps(meta, indent=2))


def lr_text(lr):
    return f"{lr.start}:{lr.stop}" if isinstance(lr, slice) else repr(lr)


def prepare_out(out, args):
    """A run folder for these settings: an --out made with other settings is refused."""
    record = {k: v for k, v in vars(args).items() if k not in ("out", "overwrite")}
    prepare_run_dir(out, record, args.overwrite, reset=lambda o: (o / "checkpoint.pth").unlink(missing_ok=True))


def check_split(dls, crops, batch_size):
    """The crops as the recipe splits them: two classes or more, a validation image, and a training
    batch (fastai drops a last batch that is not full, so fewer images than one leave no step)."""
    n_train, n_valid = len(dls.train_ds), len(dls.valid_ds)
    if len(dls.vocab) < 2:
        raise ValueError(f"--crops {crops}: images of {len(dls.vocab)} class ({', '.join(dls.vocab)}); a classifier "
                         "needs two class subfolders or more")
    if n_valid == 0:
        raise ValueError(f"--crops {crops}: {n_train} images leave none to validate (the recipe holds out a fifth): "
                         "add crops")
    if len(dls.train) == 0:
        raise ValueError(f"--crops {crops}: {n_train} images to train ({n_valid} of {n_train + n_valid} held out to "
                         f"validate) fill no batch of --batch-size {batch_size}: lower --batch-size or add crops")


def main(argv=None):
    args = parse_args(argv)
    stage1_lr, stage2_lr = parse_lr(args.stage1_lr, "--stage1-lr"), parse_lr(args.stage2_lr, "--stage2-lr")
    crops = Path(args.crops)
    if not crops.is_dir() or not any(p.is_dir() for p in crops.iterdir()):
        fail(f"--crops {crops} is not a folder of class subfolders "
                 "(make one with `python -m resnet_fastai.crops`)")
    keep_freed_memory()                     # before torch's first tensors (kitti.memory)
    from fastai.vision.all import set_seed
    from .inference import pick_device, resolve_precision
    from .plots import plot_confusion
    args.precision = resolve_precision(args.precision, pick_device("auto"))    # the run records what auto gave
    from .recipe import dataloaders
    out = Path(args.out)
    start_processes()                                  # torch.distributed, when launched on several
    set_seed(args.seed, reproducible=args.reproducible)
    dls = dataloaders(crops, bs=args.batch_size, seed=args.seed, presize=args.presize, size=args.size, num_workers=args.workers)
    if is_rank0():
        try:                                           # the data checked before the run folder is made
            check_split(dls, crops, args.batch_size)
            prepare_out(out, args)
        except ValueError as err:
            fail(err)
    broadcast_from_rank0(None)                          # the others wait for the run folder
    learn = build_learner(args, dls)
    set_precision(learn, args.precision)
    checkpoint = EpochCheckpoint(out)
    saved = checkpoint.load()
    metrics = json.loads((out / "metrics.json").read_text()) if saved and (out / "metrics.json").is_file() else {}
    metrics.update({"classes": list(dls.vocab), "arch": args.arch, "pretrained": not args.no_pretrained})
    stages = (("stage1", args.stage1_epochs, stage1_lr), ("stage2", args.stage2_epochs, stage2_lr))
    for number, (stage, epochs, lr) in enumerate(stages):
        if number == 1:
            learn.unfreeze()
        if saved and saved["stage"] > number:
            continue                                   # finished before the interruption
        if saved and saved["stage"] == number:
            if learn.opt is None:
                learn.create_opt()
            learn.model.load_state_dict(saved["model"])
            from fastcore.foundation import L
            learn.opt.load_state_dict({"state": saved["opt"]["state"], "hypers": L(saved["opt"]["hypers"])})
        if saved and saved["stage"] == number and saved["lr"]:
            state = {k: saved[k] for k in ("stage", "epochs_done", "history", "schedule", "lr_find", "lr")}
            print(f"resuming {stage} of {out} after epoch {state['epochs_done']}")
        else:
            suggestion = run_lr_find(learn, out, stage, args.lr_find_iters)
            if lr == "auto" and suggestion["valley"] is None:
                fail(f"--{stage}-lr auto needs lr_find's suggestion, which it could not make; "
                         "give the rate (the paper's: --stage1-lr 3e-3, --stage2-lr 1e-6:1e-5)")
            if lr == "auto":
                lr = suggestion["valley"] if number == 0 else slice(suggestion["valley"] / 10, suggestion["valley"])
            state = {"stage": number, "epochs_done": 0, "history": [], "schedule": [], "lr_find": suggestion,
                     "lr": lr_text(lr)}
        used_lr = parse_lr(state["lr"], "lr") if ":" in state["lr"] else float(state["lr"])
        fit_stage(learn, stage, epochs, used_lr, state, checkpoint, out)
        cm, scores, ms = evaluate(learn)
        last = state["history"][-1] if state["history"] else {}
        metrics[stage] = {"train_loss": last.get("train_loss"), "valid_loss": last.get("valid_loss"), **scores,
                          "lr_find": state["lr_find"], "lr": state["lr"], "epochs": epochs,
                          "inference_ms_per_image": ms, "classes": list(dls.vocab)}
        if is_rank0():
            save_classifier(learn, args, out)
            write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=2))
        saved = None
        if number == 0:
            checkpoint.save(learn, {"stage": 1, "epochs_done": 0, "history": [], "schedule": [], "lr_find": {},
                                    "lr": ""})              # stage 1 done; stage 2 not begun
    rank, processes = world()
    if processes > 1:             # the same on every process when DDP kept them in sync
        print(f"rank {rank} of {processes}: weights checksum "
              f"{sum(float(p.detach().abs().double().sum()) for p in learn.model.parameters()):.12g}")
    if not is_rank0():
        return
    plot_confusion(cm, list(dls.vocab), out / "confusion_matrix.png")
    print(json.dumps({s: {k: metrics[s][k] for k in ("accuracy", "f1")} for s in ("stage1", "stage2")}))
    print(f"classifier: {out / WEIGHTS_NAME}")


if __name__ == "__main__":
    main()
