"""Benchmark VoxelNet: per-stage milliseconds and GFLOP per frame, a training step, the input
pipeline on one core, peak memory. Medians over frames after a warm-up pass over all of them.

python -m voxelnet_keras.bench --config paper --data-root R --split S [--precision auto|fp32|bf16] --json OUT
"""
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import kitti
from kitti.io import write_text_atomic

from .anchors import anchors_per_cell

# total: load + fov + voxelize + network + postprocess, the network as predict runs it (one
# function); vfe, middle and rpn split the network, each timed on its own (so they sum to more)
STAGES = ("load", "fov", "voxelize", "vfe", "middle", "rpn", "network", "postprocess", "total")


def conv_gflop(positions, k, cin, cout):
    return 2 * positions * k * cin * cout / 1e9


def gflop_per_stage(config, n_points, n_voxels, n_columns, middle="sparse"):
    """Multiply-adds x 2 of what the network computes as it runs: the first middle layer on the
    voxels; the other two, the RPN's first block and its up-sampling convolution on their
    `n_columns` stored columns (sparse; one count per layer, middle layers first) or the whole
    grid (dense)."""
    from .config import grid_shape
    from .voxelize import point_features
    D, H, W = grid_shape(config)
    vfe = config["vfe_channels"]
    widths = [point_features(config)] + vfe
    g_vfe = sum(2 * n_points * cin * (cout // 2) for cin, cout in zip(widths[:-1], widths[1:]))
    g_vfe = (g_vfe + 2 * n_points * vfe[-1] * vfe[-1]) / 1e9
    m = config["middle_channels"]
    d1 = (D + 2 - 3) // 2 + 1
    d2 = d1 - 2
    d3 = (d2 + 2 - 3) // 2 + 1
    g_first = 2 * n_voxels * vfe[-1] * 27 * m[0] / 1e9
    dense_rest = conv_gflop(d2 * H * W, 27, m[0], m[1]) + conv_gflop(d3 * H * W, 27, m[1], m[2])
    # sparse: one (9 D C) x (D' F) matmul per stored column and layer (columns.py)
    sparse_rest = (2 * n_columns[1] * 9 * d1 * m[0] * d2 * m[1] + 2 * n_columns[2] * 9 * d2 * m[1] * d3 * m[2]) / 1e9
    g_middle = g_first + (sparse_rest if middle == "sparse" else dense_rest)
    sparse = middle == "sparse"
    rpn_columns = n_columns[3:]                      # after the three middle layers': block 1, then its up-sampling
    g_rpn, h, w, cin = 0.0, H, W, d3 * m[2]
    ups = []
    for b, (c, n) in enumerate(config["rpn"]["blocks"]):
        h, w = h // 2, w // 2
        positions = rpn_columns[:n] if sparse and b == 0 else [h * w] * n
        g_rpn += conv_gflop(positions[0], 9, cin, c) + sum(conv_gflop(p, 9, c, c) for p in positions[1:])
        ups.append((h, w, c))
        cin = c
    up = config["rpn"]["up_channels"]
    H2, W2 = H // 2, W // 2
    g_rpn += conv_gflop(rpn_columns[-1] if sparse else H2 * W2, 9, ups[0][2], up)
    g_rpn += sum(2 * hh * ww * c * up * (H2 // hh) ** 2 / 1e9 for hh, ww, c in ups[1:])
    anchors = anchors_per_cell(config)
    g_rpn += 2 * H2 * W2 * 3 * up * 8 * anchors / 1e9
    dense_middle = conv_gflop(d1 * H * W, 27, vfe[-1], m[0]) + dense_rest
    return {"vfe": g_vfe, "middle": g_middle, "rpn": g_rpn, "network": g_vfe + g_middle + g_rpn,
            "total": g_vfe + g_middle + g_rpn,
            "dense_middle_equivalent": dense_middle}


def matmul_peak_tflops(precision, n=4096, repeats=5):
    """The machine's matrix-product rate in the compute precision, measured now: the floor."""
    from .backend import tf
    dtype = {"fp32": tf.float32, "bf16": tf.bfloat16, "fp16": tf.float16}[precision]
    a = tf.random.normal((n, n), dtype=tf.float32)
    a, b = tf.cast(a, dtype), tf.cast(tf.transpose(a), dtype)
    product = tf.function(lambda a, b: tf.reduce_sum(tf.cast(tf.matmul(a, b)[:1, :1], tf.float32)))
    product(a, b).numpy()
    s = time.perf_counter()
    for _ in range(repeats):
        product(a, b).numpy()
    return 2 * n ** 3 * repeats / (time.perf_counter() - s) / 1e12


def bench_model(config, weights, precision):
    """The model, anchors and precision (`auto` resolved) to time: the trained model of `weights`
    (loaded as predict loads it, the file checked before TensorFlow loads), else a freshly
    initialised model, which costs the same."""
    from .predict import Detector
    if weights:
        detector = Detector(config, weights, precision)
        return detector.model, detector.anchors, detector.precision
    from .anchors import make_anchors
    from .model import build_model
    from .precision import set_precision
    precision = set_precision(precision)
    return build_model(config), make_anchors(config), precision


def time_inference(config, model, anchors, data, ids, repeats):
    from .backend import tf
    from kitti.frame import read_frame
    from .postprocess import detect
    from .predict import frame_forward
    from .voxelize import voxelize
    T = config["max_points_per_voxel"]

    @tf.function(reduce_retracing=True)
    def vfe(inputs):
        point_mask = tf.range(T)[None, None, :] < inputs["num_points"][..., None]
        features = model.feature_net(tf.cast(inputs["features"], tf.float32), point_mask, training=False)
        return tf.cast(features, model.compute_dtype)

    @tf.function(reduce_retracing=True)
    def middle(voxel_features, coords, num_points):
        return model.middle(voxel_features, coords, num_points > 0, training=False)

    @tf.function(reduce_retracing=True)
    def rpn(grid):
        return model.region_proposals(grid, training=False)

    network = frame_forward(model, config)                 # as Detector runs it

    rows, sizes = [], []
    for repeat in range(repeats + 1):        # pass 0 warms up (traces the functions for every frame's sizes)
        for frame in ids:
            t = {}
            f = read_frame(data, frame, timing=t)           # "load" and "fov", as predict times them
            s = time.perf_counter()
            v = voxelize(f.points, config)
            t["voxelize"] = time.perf_counter() - s
            inputs = {k: tf.constant(x[None]) for k, x in v.items()}
            s = time.perf_counter()                      # first, as predict runs it, straight after voxelize
            score, regression = network(inputs)
            score, regression = score[0].numpy(), regression[0].numpy()
            t["network"] = time.perf_counter() - s
            s = time.perf_counter()
            boxes, scores = detect(score, regression, anchors, config)
            kitti.Detections.project(boxes, scores, f.calib, f.image_shape).objects()
            t["postprocess"] = time.perf_counter() - s
            s = time.perf_counter()                      # then the network's parts, each alone
            vf = vfe(inputs)
            vf.numpy()
            t["vfe"] = time.perf_counter() - s
            s = time.perf_counter()
            grid = middle(vf, inputs["coords"], inputs["num_points"])
            tf.nest.flatten(grid)[0].numpy()
            t["middle"] = time.perf_counter() - s
            s = time.perf_counter()
            rpn(grid)[0].numpy()
            t["rpn"] = time.perf_counter() - s
            t["total"] = sum(t[k] for k in ("load", "fov", "voxelize", "network", "postprocess"))
            if repeat:
                rows.append(t)
                sets = model.middle.columns(inputs["coords"], inputs["num_points"] > 0)
                columns = [len(c.index) for c in sets + model.rpn.columns(sets[-1])]
                sizes.append((len(f.points), int(v["num_points"].sum()), len(v["coords"]), *columns))
    ms = {s: 1000 * float(np.median([r[s] for r in rows])) for s in STAGES}
    return ms, sizes


def time_training_step(config, data, ids, precision, steps=3):
    from .backend import tf
    import keras
    from .data import FrameSource
    from .loss import voxelnet_loss
    from .model import build_model
    source = FrameSource(data.root, config)
    model = build_model(config)
    optimizer = keras.optimizers.SGD(learning_rate=0.01, momentum=0.9)
    batches = [{k: tf.constant(v[None]) for k, v in source.example(i).items()} for i in ids[:steps + 1]]

    @tf.function(reduce_retracing=True)
    def step(batch):
        with tf.GradientTape() as tape:
            score, regression = model(batch, training=True)
            loss, _, _ = voxelnet_loss(score, regression, batch["labels"], batch["residuals"], config)
        grads = tape.gradient(loss, model.trainable_variables)
        optimizer.apply(grads, model.trainable_variables)
        return loss

    times = []
    for batch in (batches * 2)[:steps + 1]:
        s = time.perf_counter()
        float(step(batch))
        times.append(time.perf_counter() - s)
    return 1000 * float(np.median(times[1:]))


def pipeline_one_core(config_name, root, split, frames):
    """Frames per second of read + FOV crop + augment + voxelise + targets, pinned to one core."""
    code = (
        "import os, sys, time\n"
        "os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})\n"
        "from voxelnet_keras.config import load_config\n"
        "from voxelnet_keras.data import FrameSource\n"
        f"src = FrameSource({str(root)!r}, load_config({config_name!r}), augment=True)\n"
        f"ids = (src.data.ids({split!r}) * 20)[:{frames}]\n"
        "src.example(ids[0])\n"
        "t = time.perf_counter()\n"
        "for e, i in enumerate(ids): src.example(i, epoch=e)\n"
        "print(len(ids) / (time.perf_counter() - t))\n")
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=Path(__file__).resolve().parents[1])
    if out.returncode:
        raise RuntimeError(out.stderr[-2000:])
    return float(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    from kitti.cli import PRECISION_AUTO, command_parser, fail, out_file, positive_int
    from kitti.hardware import cpu_summary
    from .config import PRECISIONS
    p = command_parser("python -m voxelnet_keras.bench",
                       "Benchmark VoxelNet: milliseconds and GFLOP per stage, a training step and the input "
                       "pipeline, written to --json (python -m tools.benchmarks adds it to docs/benchmarks.md).",
                       "python -m voxelnet_keras.bench --config paper --data-root ../shared/kitti_sample "
                       "--split sample --json bench.json")
    p.add_argument("--config", help="config name or JSON file (default: config.json beside --weights, else paper)")
    p.add_argument("--data-root", required=True, help="KITTI root holding training/ and ImageSets/")
    p.add_argument("--split", default="sample", help="ImageSets name or a file of frame ids")
    p.add_argument("--precision", choices=PRECISIONS, default="auto", help=f"compute precision; {PRECISION_AUTO}")
    p.add_argument("--middle", choices=["dense", "sparse"], help="middle layers (default: the config's)")
    p.add_argument("--weights", help="trained weights, or their run folder (default: a freshly initialised model; "
                   "the cost is the same)")
    p.add_argument("--repeats", type=positive_int, default=2, help="runs of each frame")
    p.add_argument("--no-train-step", action="store_true", help="skip timing a training step")
    p.add_argument("--json", type=out_file, required=True, help="write the figures here")
    args = p.parse_args(argv)
    from .config import grid_shape, load_config, weights_config
    args.config = args.config or (weights_config(args.weights) if args.weights else "paper")
    try:                                  # the config and frames checked before TensorFlow loads
        config = load_config(args.config)
        if args.middle:
            config["middle"] = args.middle
        data = kitti.Dataset(args.data_root)
        ids = data.ids(args.split)
        for frame in ids:
            data.check_frame(frame, labels=False)
        model, anchors, args.precision = bench_model(config, args.weights, args.precision)
    except (FileNotFoundError, ValueError) as err:         # KittiFormatError is a ValueError; weights that do not load
        fail(err)
    ms, sizes = time_inference(config, model, anchors, data, ids, args.repeats)
    points, real, voxels, *columns = (int(np.median([s[i] for s in sizes])) for i in range(len(sizes[0])))
    middle = model.middle.mode                   # as the model runs (older configs: its default)
    gflop = gflop_per_stage(config, real, voxels, columns, middle)
    peak = matmul_peak_tflops(args.precision)
    floor_ms = gflop["total"] / peak
    result = {"command": "voxelnet_keras.bench", "cpu": cpu_summary(), "config": args.config, "precision": args.precision,
              "middle": middle, "frames": len(ids), "repeats": args.repeats, "ms": ms,
              "gflop": gflop, "matmul_peak_tflops": peak, "floor_ms": floor_ms,
              "ratio_to_floor": ms["total"] / floor_ms,
              "median_points_in_view": points, "median_voxels": voxels, "median_active_columns": columns[:3],
              "grid_columns": int(np.prod(grid_shape(config)[1:])), "median_rpn_columns": columns[3:],
              "rpn_grid_columns": int(np.prod(grid_shape(config)[1:])) // 4}
    if not args.no_train_step:
        result["train_step_ms_batch1"] = time_training_step(config, data, ids, args.precision)
    result["pipeline_frames_per_s"] = {"one_core": pipeline_one_core(args.config, data.root, args.split, 30)}
    result["peak_memory_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    write_text_atomic(args.json, json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    print(f"to add it to docs/benchmarks.md: python -m tools.benchmarks {args.json}")


if __name__ == "__main__":
    main()
