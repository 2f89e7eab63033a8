"""The GPU check: a short VoxelNet training at the paper grid and one classifier epoch at 224 px,
each in its own process (one framework each), on synthetic KITTI made on the spot.

python -m tools.gpu_check --json gpu_check.json [--benchmarks-md]    # on a GPU: under 10 minutes
python -m tools.gpu_check --tiny --json out.json                     # small sizes, runs on a CPU (the tests)

Prints, per part: time per step (VoxelNet) or per epoch (classifier), peak accelerator memory,
and the precision the kernels ran in (bf16 where the GPU has it, fp16 with loss scaling where
not; on a CPU bf16 where it computes bf16 natively, else fp32; --precision overrides).
"""
import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from kitti.cli import PRECISION_AUTO, command_parser, out_file

REPO = Path(__file__).resolve().parent.parent
SIZES = {"full": {"frames": 24, "config": "paper", "steps": 20, "arch": "resnet101", "size": 224, "presize": 460,
                  "per_class": 40, "bs": 16},
         "tiny": {"frames": 8, "config": "small", "steps": 2, "arch": "resnet18", "size": 32, "presize": 40,
                  "per_class": 8, "bs": 4}}


def voxelnet_part(root, work, sizes, precision):
    import keras
    from voxelnet_keras.backend import tf
    from voxelnet_keras import train
    from voxelnet_keras.precision import resolve_precision
    from kitti.io import read_csv
    gpus = tf.config.list_physical_devices("GPU")
    precision = resolve_precision(precision)
    split = work / "steps.txt"
    ids = (root / "ImageSets" / "train.txt").read_text().split()
    split.write_text("\n".join((ids * sizes["steps"])[:sizes["steps"]]) + "\n")
    # two epochs of the same frames: the second one's time has no tracing in it
    train.main(["--config", sizes["config"], "--data-root", str(root), "--split", str(split), "--out",
                str(work / "voxelnet"), "--epochs", "2", "--batch-size", "1", "--no-augment", "--precision", precision])
    rows = read_csv(work / "voxelnet" / "history.csv")
    memory = tf.config.experimental.get_memory_info("GPU:0")["peak"] / 2 ** 20 if gpus else None
    return {"device": gpus[0].name if gpus else "cpu", "precision": precision, "config": sizes["config"],
            "ms_per_step": 1000 * float(rows[-1]["seconds"]) / sizes["steps"], "peak_memory_mb": memory,
            "compute_dtype": keras.mixed_precision.dtype_policy().compute_dtype}


def classifier_part(root, work, sizes, precision):
    import torch
    from resnet_fastai import crops, train
    gpu = torch.cuda.is_available()
    from resnet_fastai.inference import resolve_precision
    precision = resolve_precision(precision, "cuda" if gpu else "cpu")
    crops.make_crops(root, "train", work / "crops", per_class=sizes["per_class"], seed=0, progress=False)
    start = time.perf_counter()
    train.main(["--crops", str(work / "crops"), "--out", str(work / "classifier"), "--arch", sizes["arch"],
                "--no-pretrained", "--stage1-epochs", "1", "--stage1-lr", "1e-3", "--stage2-epochs", "1",
                "--stage2-lr", "1e-5:1e-4", "--presize", str(sizes["presize"]), "--size", str(sizes["size"]),
                "--lr-find-iters", "2", "--batch-size", str(sizes["bs"]), "--precision", precision])
    total = time.perf_counter() - start
    return {"device": torch.cuda.get_device_name(0) if gpu else "cpu", "precision": precision, "arch": sizes["arch"],
            "size": sizes["size"], "seconds_two_epochs_with_lr_find": total,
            "peak_memory_mb": torch.cuda.max_memory_allocated() / 2 ** 20 if gpu else None}


PARTS = {"voxelnet": voxelnet_part, "classifier": classifier_part}


def main(argv=None):
    p = command_parser("python -m tools.gpu_check",
                       "The GPU check: a short VoxelNet training at the paper grid and one classifier run at "
                       "224 px, each in its own process, printing time per step, peak memory and precision.",
                       "python -m tools.gpu_check --json gpu_check.json --benchmarks-md")
    p.add_argument("--json", type=out_file, required=True, help="write the figures here")
    p.add_argument("--tiny", action="store_true", help="small sizes (a CPU test of the script itself)")
    p.add_argument("--precision", choices=["fp32", "bf16", "fp16", "auto"], default="auto",
                   help=f"compute precision of both parts; {PRECISION_AUTO}")
    p.add_argument("--benchmarks-md", action="store_true", help="also file the figures in docs/benchmarks.md (tools.benchmarks)")
    p.add_argument("--part", choices=list(PARTS), help=argparse.SUPPRESS)      # the child processes
    p.add_argument("--work", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    sizes = SIZES["tiny" if args.tiny else "full"]
    if args.part:
        work = Path(args.work)
        result = PARTS[args.part](work / "kitti", work, sizes, args.precision)
        Path(args.json).write_text(json.dumps(result, indent=2))
        return 0
    from kitti import synth
    from kitti.io import write_text_atomic
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        synth.generate(work / "kitti", sizes["frames"], seed=0)
        results = {"command": "gpu_check", "sizes": "tiny" if args.tiny else "full"}
        for part in PARTS:
            out = work / f"{part}.json"
            cmd = [sys.executable, "-u", "-m", "tools.gpu_check", "--part", part, "--work", str(work),
                   "--json", str(out)] + (["--tiny"] if args.tiny else []) + \
                  ["--precision", args.precision]
            proc = subprocess.run(cmd, cwd=REPO)
            if proc.returncode:
                print(f"error: the {part} part failed (exit {proc.returncode}); its output is above", file=sys.stderr)
                return 1
            results[part] = json.loads(out.read_text())
            print(f"{part}: {json.dumps(results[part])}", flush=True)
    write_text_atomic(args.json, json.dumps(results, indent=2))
    if args.benchmarks_md:
        from tools.benchmarks import file_results
        file_results([args.json])
    return 0


if __name__ == "__main__":
    sys.exit(main())
