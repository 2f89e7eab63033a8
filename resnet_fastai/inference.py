"""Load a trained classifier without unpickling anything and classify RGB crops."""
import json
from pathlib import Path

import numpy as np

from kitti.runs import in_run

WEIGHTS_NAME = "classifier.pth"                 # what a training run writes in its folder, classifier.json beside it


def pick_device(name="auto"):
    """"auto": CUDA where torch sees a GPU, else the CPU; "cuda" without one is an error."""
    import torch
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda: torch sees no CUDA GPU here (use --device cpu or auto)")
    return name


def read_meta(path, archs):
    """classifier.json (written beside the weights by training): arch, classes, presize and size, checked."""
    try:
        meta = json.loads(Path(path).read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}, line {err.lineno}: not JSON ({err.msg})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: expected a JSON object with arch, classes, presize and size")
    problems = []
    if meta.get("arch") not in archs:
        problems.append(f"arch {meta.get('arch')!r} is not one of {', '.join(archs)}")
    classes = meta.get("classes")
    if not (isinstance(classes, list) and classes and all(isinstance(c, str) for c in classes)):
        problems.append(f"classes {classes!r} is not a list of class names")
    for key in ("presize", "size"):
        if not (isinstance(meta.get(key), int) and meta[key] > 0):
            problems.append(f"{key} {meta.get(key)!r} is not a positive whole number of pixels")
    if problems:
        raise ValueError(f"{path}: " + "; ".join(problems))
    return meta


def run_files(path):
    """A run folder or its classifier.pth -> (the weights file, its classifier.json read and
    checked), before torch loads (FileNotFoundError, ValueError)."""
    from . import ARCH_NAMES
    weights = in_run(path, WEIGHTS_NAME)
    meta_path = weights.with_name("classifier.json")
    for needed in (weights, meta_path):
        if not needed.is_file():
            raise FileNotFoundError(f"classifier weights {weights}: {needed} not found (training writes "
                                    "classifier.pth and classifier.json side by side: "
                                    "`python -m resnet_fastai.train --crops CROPS --out RUN`)")
    return weights, read_meta(meta_path, ARCH_NAMES)


def resolve_precision(name, device):
    """"auto" (kitti.hardware's rule, as the VoxelNet side has it): bf16 on a CUDA GPU that has
    it, fp16 on an older one; on a CPU bf16 where it computes bf16 natively, else fp32."""
    import torch
    from kitti.hardware import cpu_precision, gpu_precision
    if name != "auto":
        return name
    if device != "cuda":
        return cpu_precision()
    return gpu_precision(torch.cuda.is_bf16_supported())


def frozen_graph(model, batch_size, size, dtype):
    """The model traced at (batch_size, 3, size, size), channels-last, frozen (BatchNorm folded
    into the convolutions) and run by oneDNN's graph fuser, under autocast to `dtype` if given:
    the CPU path (ResNet-101 at 224 px, batches of 16: 10 ms per crop in bf16 against 20 eager;
    docs/benchmarks.md)."""
    import warnings
    import torch
    torch.jit.enable_onednn_fusion(True)
    x = torch.zeros(batch_size, 3, size, size).contiguous(memory_format=torch.channels_last)
    with warnings.catch_warnings(), torch.inference_mode():
        warnings.simplefilter("ignore", FutureWarning)          # torch.jit's deprecation notice
        with torch.autocast("cpu", dtype=dtype or torch.bfloat16, enabled=dtype is not None, cache_enabled=False):
            graph = torch.jit.freeze(torch.jit.trace(model, x))
            for _ in range(2):                                   # the profiling runs that fuse the graph
                graph(x)
    return graph


class Classifier:
    """`Classifier.load(run_or_weights)`; `.predict(images)` -> (class names, probabilities).
    On a CPU the network runs as a frozen oneDNN graph (`frozen_graph`) on batches padded to
    `batch_size` (one shape, traced once); elsewhere as the eager module."""

    def __init__(self, model, classes, presize, size, batch_size=16, precision="fp32", frozen=True):
        import torch
        # channels-last halves the CPU time of oneDNN's convolutions (measured: docs/benchmarks.md)
        self.model, self.classes = model.eval().to(memory_format=torch.channels_last), list(classes)
        self.precision = resolve_precision(precision, next(model.parameters()).device.type)
        self.presize, self.size, self.batch_size = presize, size, batch_size
        self.frozen, self.graph = frozen, None                   # built at the first CPU batch
        from .recipe import validation_pipelines
        self.item, self.batch = validation_pipelines(presize, size)

    @classmethod
    def load(cls, path, device="auto", precision="fp32", frozen=True):
        """`path`: a run folder, or its classifier.pth (classifier.json beside it); `device` cpu,
        cuda or auto (see pick_device); `precision` bf16 or fp16 runs the network under autocast, auto
        as resolve_precision picks;
        `frozen` False keeps the eager module on a CPU too."""
        weights, meta = run_files(path)
        import torch
        from fastai.vision.all import create_vision_model
        from .recipe import ARCHS
        device = pick_device(device)
        model = create_vision_model(ARCHS[meta["arch"]], len(meta["classes"]), pretrained=False)
        try:
            state = torch.load(weights, map_location=device, weights_only=True)
        except Exception as err:  # torch raises several types for a corrupt or foreign file
            raise ValueError(f"{weights}: not a state dict that resnet_fastai.train wrote "
                             f"(torch.load: {type(err).__name__})") from None
        try:
            model.load_state_dict(state)
        except Exception as err:  # missing keys, other shapes: another architecture or class count
            detail = str(err).strip().splitlines()[-1].strip()[:200]       # the first mismatch torch names
            raise ValueError(f"{weights}: does not fit the {meta['arch']} with {len(meta['classes'])} classes that "
                             f"classifier.json names ({detail})") from None
        return cls(model.to(device), meta["classes"], meta["presize"], meta["size"], precision=precision, frozen=frozen)

    def preprocess(self, images):
        import torch
        from fastai.vision.all import PILImage, TensorImage
        items = [self.item(PILImage.create(np.ascontiguousarray(img))) for img in images]
        return self.batch(TensorImage(torch.stack(items)))

    def probabilities(self, images):
        """(N, classes) softmax probabilities of RGB uint8 arrays of any size, in batches."""
        import torch
        out = []
        device = next(self.model.parameters()).device
        dtype = {"bf16": torch.bfloat16, "fp16": torch.float16}.get(self.precision)
        if self.frozen and device.type == "cpu" and len(images) and self.graph is None:
            self.graph = frozen_graph(self.model, self.batch_size, self.size, dtype)
        with torch.inference_mode(), torch.autocast(device.type, dtype=dtype or torch.bfloat16, enabled=dtype is not None,
                                                    cache_enabled=False):
            for start in range(0, len(images), self.batch_size):
                x = self.preprocess(images[start:start + self.batch_size])
                x = x.to(device).contiguous(memory_format=torch.channels_last)
                n = len(x)
                if self.graph is not None:              # pad to the traced batch
                    x = torch.cat([x, x.new_zeros((self.batch_size - n, *x.shape[1:]))]).contiguous(
                        memory_format=torch.channels_last)
                    logits = self.graph(x)[:n]
                else:
                    logits = self.model(x)
                out.append(torch.softmax(logits.float(), -1).cpu().numpy())
        return np.concatenate(out) if out else np.zeros((0, len(self.classes)))

    def predict(self, images):
        probs = self.probabilities(images)
        return [self.classes[i] for i in probs.argmax(1)], probs
