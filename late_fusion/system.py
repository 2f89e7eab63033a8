"""The two trained networks and the projection between them: VoxelNet's class-agnostic boxes in
the camera's view, each projected once into image_2, and the ResNet's class for every crop large
enough to name."""
import time

import numpy as np

from kitti.frame import in_memory_frame, read_frame
from kitti.geometry import crop_box
from resnet_fastai.inference import run_files
from voxelnet_keras.config import load_config, weights_config
from voxelnet_keras.runio import weights_file

from .fused_frame import FusedFrame

MIN_CROP_PIXELS = 8          # a projected box narrower or lower than this is too small to classify


class UserError(Exception):
    """Bad input: reported as one line on stderr, exit status 2."""


def darken(image, gamma):
    """Low light: intensities to the power gamma (gamma > 1 is darker)."""
    if gamma == 1.0:
        return image
    return (255.0 * (image.astype(np.float32) / 255.0) ** gamma).astype(np.uint8)


def large_enough(crop):
    return crop is not None and min(crop.shape[:2]) >= MIN_CROP_PIXELS


def crops_to_classify(detections, image):
    """The image crops the classifier will see, and for each box the index of its crop or why it
    has none."""
    crops, where = [], []
    for inside, box2d in zip(detections.in_image, detections.box2d):
        crop = crop_box(image, box2d) if inside else None
        if not inside:
            where.append("outside the image")
        elif not large_enough(crop):
            where.append(f"too small to classify ({'0x0' if crop is None else f'{crop.shape[1]}x{crop.shape[0]}'} px)")
        else:
            where.append(len(crops))
            crops.append(crop)
    return crops, where


def share_gpu():
    """TensorFlow takes GPU memory as it needs it, so torch can run beside it."""
    from voxelnet_keras.backend import tf
    for gpu in tf.config.list_physical_devices("GPU"):
        tf.config.experimental.set_memory_growth(gpu, True)


class Fusion:
    """The two trained networks and the projection between them."""

    def __init__(self, voxelnet_weights, classifier_weights, config=None, precision="fp32", device="auto"):
        try:                        # both runs' files, checked before either framework loads
            voxelnet_file = weights_file(voxelnet_weights)
            classifier_file, _ = run_files(classifier_weights)
        except FileNotFoundError as err:
            raise UserError(f"{err}; pass --voxelnet-weights and --classifier-weights, or try "
                            "`python fusion.py --demo --frame 000123`") from None
        except ValueError as err:
            raise UserError(str(err)) from None
        self.weights = {"voxelnet": voxelnet_file, "classifier": classifier_file}      # the files loaded
        self.config = load_config(config or weights_config(voxelnet_file))
        share_gpu()
        from voxelnet_keras.predict import Detector
        from resnet_fastai import Classifier
        try:
            self.detector = Detector(self.config, voxelnet_file, precision)
            self.classifier = Classifier.load(classifier_file, device=device, precision=precision)
            self.precision = "+".join(dict.fromkeys((self.detector.precision, self.classifier.precision)))
        except (FileNotFoundError, ValueError) as err:
            raise UserError(str(err)) from None

    def run(self, data, frame_id, score_threshold=None, gamma=1.0, labels=False):
        """One frame of a kitti.Dataset, read (with its labels if `labels`) and fused."""
        timing = {}
        frame = read_frame(data, frame_id, image=True, labels=labels, timing=timing)
        return self.fuse_frame(frame, score_threshold, gamma, timing)

    def fuse(self, points, image, calib, score_threshold=None, gamma=1.0):
        """A Velodyne cloud (N, 4), its RGB image and kitti.Calibration, in memory, through both networks."""
        t = time.perf_counter()
        frame = in_memory_frame(points, image, calib)
        return self.fuse_frame(frame, score_threshold, gamma, {"load": 0.0, "fov": time.perf_counter() - t})

    def fuse_frame(self, frame, score_threshold=None, gamma=1.0, timing=None):
        """A kitti.frame.Frame with its image: the detector's boxes, projected once, and a class for
        each one the image (darkened by `gamma`) shows large enough."""
        timing = {} if timing is None else timing
        return self.classify(frame, self.detector.detect(frame, score_threshold, timing), gamma, timing)

    def classify(self, frame, detections, gamma=1.0, timing=None):
        """The classifier on the crops of boxes already detected (the LiDAR does not see the light)."""
        timing = {} if timing is None else timing
        t = time.perf_counter()
        image = darken(frame.image, gamma)
        crops, where = crops_to_classify(detections, image)
        timing["project"] = time.perf_counter() - t
        t = time.perf_counter()
        probabilities = [None] * len(detections)
        if crops:
            _, probs = self.classifier.predict(crops)
            for k, crop in enumerate(where):
                if isinstance(crop, int):
                    probabilities[k] = dict(zip(self.classifier.classes, map(float, probs[crop])))
        timing["classify"] = time.perf_counter() - t
        return FusedFrame(frame, detections, probabilities, [None if isinstance(w, int) else w for w in where],
                          image, gamma, timing)
