"""Run a trained VoxelNet over a split and write KITTI result files (type `Object`).

python -m voxelnet_keras.predict --weights W|RUN --config paper --data-root R --split S --out DIR
    [--score-threshold X] [--precision fp32|bf16|fp16]
"""
import os
import time
import warnings
from pathlib import Path

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")

import numpy as np

STAGES = ("load", "fov", "voxelize", "network", "postprocess")
# Keras warns, and goes on with fresh weights, where a nested layer of the model has no group in the file.
FRESH_WEIGHTS_WARNING = "freshly-initialized weights"


def load_weights(model, weights, config_name):
    """The weights into the model, all of them: a file of another config (other layers, widths or
    shapes) is an error naming both, never a model left part fresh; an unreadable file says so."""
    with warnings.catch_warnings(record=True) as caught:          # the filters as they were, and
        warnings.filterwarnings("always", f".*{FRESH_WEIGHTS_WARNING}", UserWarning)   # this one every time
        try:
            model.load_weights(weights)
            problem = None
        except OSError as err:                      # h5py: not an HDF5 file, truncated
            raise ValueError(f"VoxelNet weights {weights}: cannot read the file ({str(err).splitlines()[0]})") from None
        except Exception as err:                    # Keras: layers with no or other-shaped variables
            lines = str(err).splitlines() or [type(err).__name__]
            problem = next((line for line in lines if line.startswith("Layer ")), lines[0])
    fresh = [w for w in caught if FRESH_WEIGHTS_WARNING in str(w.message)]
    for w in caught:
        if w not in fresh:                                            # already filtered: shown as they came
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    if problem or fresh:
        raise ValueError(f"VoxelNet weights {weights} do not fit config {config_name!r} "
                         f"({problem or str(fresh[0].message).split(':')[0]}): pass the config they were trained with "
                         "(--config; training writes it as config.json beside the weights)")


def frame_forward(model, config):
    """The network on one frame's voxels at inference (BatchNorm as the config's inference.batchnorm,
    see layers.BatchNorm), for any number of voxels: traced once, not again at the second frame's count."""
    from .backend import tf
    from .voxelize import voxel_shapes
    frame = {k: tf.TensorSpec((1, *shape), dtype) for k, (shape, dtype) in voxel_shapes(config).items()}
    return tf.function(lambda inputs: model(inputs, training=False), input_signature=[frame])


class Detector:
    """A VoxelNet with its config and anchors: LiDAR cloud -> kitti.Detections, timed by stage."""

    def __init__(self, config, weights, precision="fp32"):
        from .runio import weights_file
        self.weights = weights = weights_file(weights)          # a file, or the run folder holding it
        from .backend import tf
        from .anchors import make_anchors
        from .model import build_model
        from .precision import set_precision
        self.precision = set_precision(precision)            # auto resolved
        self.tf = tf
        self.config = config
        self.anchors = make_anchors(config)
        self.model = build_model(config)
        load_weights(self.model, weights, config["name"])
        self.forward = frame_forward(self.model, config)

    def detect(self, frame, score_threshold=None, timing=None, counts=None):
        """A kitti.frame.Frame (its points in the camera's view) -> kitti.Detections, projected into
        the image; `timing` gets each stage's seconds, `counts` as postprocess.detect."""
        import kitti
        from .postprocess import detect
        from .voxelize import voxelize
        timing = {} if timing is None else timing
        t = time.perf_counter()
        voxels = voxelize(frame.points, self.config)
        timing["voxelize"] = time.perf_counter() - t
        t = time.perf_counter()
        if len(voxels["coords"]) == 0:
            timing["network"] = timing["postprocess"] = 0.0
            if counts is not None:
                counts.update(candidates=0, after_nms=0)
            return kitti.Detections.project(np.zeros((0, 7)), np.zeros(0), frame.calib, frame.image_shape)
        inputs = {k: self.tf.constant(v[None]) for k, v in voxels.items()}
        score, regression = self.forward(inputs)
        score, regression = score[0].numpy(), regression[0].numpy()
        timing["network"] = time.perf_counter() - t
        t = time.perf_counter()
        boxes, scores = detect(score, regression, self.anchors, self.config, score_threshold, counts)
        detections = kitti.Detections.project(boxes, scores, frame.calib, frame.image_shape)
        timing["postprocess"] = time.perf_counter() - t
        return detections


def main(argv=None):
    from kitti.cli import PRECISION_AUTO, command_parser, fail, out_folder, probability, shard, take_shard
    from .config import PRECISIONS
    p = command_parser("python -m voxelnet_keras.predict",
                       "Run a trained VoxelNet over a split and write one KITTI result file per frame "
                       "(type Object, the VoxelNet score last).",
                       "python -m voxelnet_keras.predict --weights runs/voxelnet/voxelnet.weights.h5 "
                       "--data-root data/kitti --split val --out results/voxelnet")
    p.add_argument("--weights", required=True, help="a .weights.h5 file written by voxelnet_keras.train, or its run folder")
    p.add_argument("--config", help="config name or JSON (default: config.json beside the weights, else paper)")
    p.add_argument("--data-root", required=True, help="KITTI root holding training/ and ImageSets/")
    p.add_argument("--split", required=True, help="ImageSets name or a file of frame ids")
    p.add_argument("--out", type=out_folder, required=True, help="folder for the <id>.txt result files")
    p.add_argument("--score-threshold", type=probability, help="default: the config's inference.score_threshold")
    p.add_argument("--shard", type=shard, default=(0, 1), metavar="I/N",
                   help="predict only every N-th frame from the I-th: N processes fill one --out between them")
    p.add_argument("--precision", choices=PRECISIONS, default="auto", help=f"compute precision; {PRECISION_AUTO}")
    args = p.parse_args(argv)
    import kitti
    from kitti.frame import read_frame
    from kitti.runs import ResultLog, file_stamp
    from .config import load_config, weights_config
    try:
        config = load_config(args.config or weights_config(args.weights))
        data = kitti.Dataset.for_split(args.data_root, args.split)
        ids = take_shard(data.ids(args.split), args.shard)
        detector = Detector(config, args.weights, args.precision)
    except (FileNotFoundError, ValueError) as err:
        fail(err)
    out = Path(args.out)
    log = ResultLog(out, {"command": "voxelnet_keras.predict", "weights": file_stamp(detector.weights), "config": config,
                          "data_root": str(Path(args.data_root).resolve()), "part": data.part.name,
                          "score_threshold": args.score_threshold, "precision": detector.precision})
    written, ids = len(ids), log.todo(ids)
    totals = {s: [] for s in STAGES}
    uncapped = []
    try:
        for frame_id in ids:
            timing, counts = {}, {}
            detections = detector.detect(read_frame(data, frame_id, timing=timing), args.score_threshold, timing, counts)
            objects = detections.objects()
            kitti.write_labels(out / f"{frame_id}.txt", objects)
            log.finished(frame_id)
            for s in STAGES:
                totals[s].append(timing.get(s, 0.0))
            uncapped.append(counts["after_nms"])
            print(f"{frame_id}: {len(objects)} detections ({counts['after_nms']} after NMS, before the cap of "
                  f"{config['inference']['max_detections']})")
    except (FileNotFoundError, ValueError) as err:     # a frame's files missing or malformed
        fail(err)
    if ids:
        print(f"boxes per frame after NMS, before the cap: mean {np.mean(uncapped):.1f}, max {max(uncapped)}")
        skip = 1 if len(ids) > 1 else 0  # the first frame traces the graph
        print("median ms per frame (first frame excluded): " + ", ".join(
            f"{s} {1000 * np.median(v[skip:]):.1f}" for s, v in totals.items()) +
            f", total {1000 * np.median(np.sum([v[skip:] for v in totals.values()], 0)):.1f}")
    print(f"wrote {len(ids)} result files to {out} ({written - len(ids)} already there; precision {detector.precision})")


if __name__ == "__main__":
    main()
