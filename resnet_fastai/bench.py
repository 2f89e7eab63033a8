"""Benchmark the classifier: milliseconds per crop in batches, after a warm-up.

python -m resnet_fastai.bench --arch resnet101 --batch-size 16 --precision fp32|bf16 --json OUT
"""
import json
import time

import numpy as np

from kitti.io import write_text_atomic


def main(argv=None):
    from kitti.cli import command_parser, out_file, positive_int
    from . import ARCH_NAMES
    p = command_parser("python -m resnet_fastai.bench",
                       "Benchmark the classifier's forward pass: milliseconds per crop, written to --json (python -m tools.benchmarks adds it to docs/benchmarks.md).",
                       "python -m resnet_fastai.bench --arch resnet101 --json bench.json")
    p.add_argument("--arch", default="resnet101", choices=ARCH_NAMES, help="torchvision ResNet")
    p.add_argument("--batch-size", type=positive_int, default=16, help="crops per batch")
    p.add_argument("--precision", choices=["fp32", "bf16", "auto"], default="auto",
                   help="compute precision on the CPU; auto: bf16 where the CPU computes it natively (AMX, "
                        "AVX-512 BF16), else fp32")
    p.add_argument("--batches", type=positive_int, default=5, help="timed batches after a warm-up")
    p.add_argument("--size", type=positive_int, default=224, help="crop side in pixels")
    p.add_argument("--json", type=out_file, required=True, help="write the figures here")
    args = p.parse_args(argv)
    import torch
    from fastai.vision.all import create_vision_model
    from kitti.hardware import cpu_summary
    from .inference import frozen_graph, resolve_precision
    args.precision = resolve_precision(args.precision, "cpu")
    from .recipe import ARCHS
    model = create_vision_model(ARCHS[args.arch], 5, pretrained=False).eval().to(memory_format=torch.channels_last)
    x = torch.randn(args.batch_size, 3, args.size, args.size).contiguous(memory_format=torch.channels_last)
    dtype = torch.bfloat16 if args.precision == "bf16" else None

    def ms_per_image(network):
        times = []
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=dtype is not None,
                                                    cache_enabled=False):
            for _ in range(args.batches + 1):
                start = time.perf_counter()
                torch.softmax(network(x).float(), -1)
                times.append(time.perf_counter() - start)
        return 1000 * float(np.median(times[1:])) / args.batch_size

    eager = ms_per_image(model)
    frozen = ms_per_image(frozen_graph(model, args.batch_size, args.size, dtype))
    # what Classifier runs on a CPU: the frozen oneDNN graph
    result = {"command": "resnet_fastai.bench", "cpu": cpu_summary(), "arch": args.arch, "batch_size": args.batch_size, "memory": "channels_last",
              "precision": args.precision, "ms_per_image": frozen, "eager_ms_per_image": eager,
              "threads": torch.get_num_threads()}
    write_text_atomic(args.json, json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    print(f"to add it to docs/benchmarks.md: python -m tools.benchmarks {args.json}")


if __name__ == "__main__":
    main()
