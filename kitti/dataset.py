"""A KITTI object-detection data root: training/{velodyne,image_2,calib,label_2} and ImageSets/."""
import sys
from pathlib import Path

from .calib import Calibration
from .errors import KittiFormatError
from .io import KITTI_TYPES, check_frame_id, read_image, read_labels, read_velodyne

SCAN_CHECK_POINTS = 4096    # points a frame check reads: enough to tell a scan that is not KITTI's format
LAYOUT = ("training/velodyne/<id>.bin, training/image_2/<id>.png, training/calib/<id>.txt, "
          "training/label_2/<id>.txt and ImageSets/<split>.txt")
# The standard splits of VoxelNet and OpenPCDet (train 3,712 / val 3,769 of the 7,481 training frames,
# trainval both, test the 7,518 frames of testing/), for a root unzipped from KITTI's archives,
# which carry none.
STANDARD_SPLITS = Path(__file__).parent / "splits"


class Dataset:
    def __init__(self, root, part="training"):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"KITTI data root {self.root} does not exist (expected {LAYOUT})")
        self.part = self.root / part

    @classmethod
    def for_split(cls, root, split):
        """The part of the root a split's frames are in: testing/ for `test` where the root has one
        or no ImageSets/ (KITTI's unlabelled test frames), else training/ (a synthetic root's test split)."""
        return cls(root, "testing" if split == "test" and cls._kitti_test(Path(root)) else "training")

    @staticmethod
    def _kitti_test(root):
        return (root / "testing").is_dir() or not (root / "ImageSets").is_dir()

    def split_file(self, split):
        """ImageSets/<split>.txt of the root, or the standard split shipped here where the root has
        no ImageSets/."""
        own = self.root / "ImageSets" / f"{split}.txt"
        if (self.root / "ImageSets").is_dir() or not (STANDARD_SPLITS / f"{split}.txt").is_file():
            return own
        return STANDARD_SPLITS / f"{split}.txt"

    def ids(self, split):
        """Frame ids of ImageSets/<split>.txt (`split` a name like 'val' or a path to a list);
        'trainval' without its own file is train followed by val. A standard split shipped here (the
        root has no ImageSets/) keeps the frames this root holds, said in one line on stderr."""
        path = Path(split)
        if not path.is_file():
            path = self.split_file(split)
        if not path.is_file() and split == "trainval":
            return sorted(set(self.ids("train")) | set(self.ids("val")))
        if not path.is_file():
            raise FileNotFoundError(f"split {split!r}: neither a file nor {path}")
        if split == "test" and self.part.name == "training" and self._kitti_test(self.root):
            raise ValueError(f"split 'test' of {self.root} lists KITTI's unlabelled testing/ frames: predict "
                             "and fusion read them; training and evaluation need labelled frames (train, val)")
        ids = []
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if line.strip():
                try:
                    ids.append(check_frame_id(line.strip()))
                except ValueError as err:
                    raise KittiFormatError(path, str(err), n) from None
        if path.parent == STANDARD_SPLITS:
            held = {f.stem for kind, suffix in (("velodyne", ".bin"), ("label_2", ".txt"))
                    for f in (self.part / kind).glob(f"*{suffix}")}
            listed, ids = len(ids), [i for i in ids if i in held]
            print(f"note: {self.root} has no ImageSets/: split {split!r} is the standard one shipped in {path} "
                  f"({listed:,} frames, {len(ids):,} of them in this root)", file=sys.stderr)
        if not ids:             # never a command that runs on nothing and says it is done
            held = " that this root holds" if path.parent == STANDARD_SPLITS else ""
            raise KittiFormatError(path, f"lists no frames{held} (expected one six-digit id a line)")
        return ids

    def path(self, kind, frame_id, suffix):
        frame_id = check_frame_id(frame_id)
        path = self.part / kind / f"{frame_id}{suffix}"
        if not path.is_file():
            raise FileNotFoundError(f"frame {frame_id} is not in data root {self.root}: {path} is missing")
        return path

    def velodyne(self, frame_id):
        return read_velodyne(self.path("velodyne", frame_id, ".bin"))

    def image(self, frame_id):
        return read_image(self.path("image_2", frame_id, ".png"))

    def calib(self, frame_id):
        return Calibration.from_file(self.path("calib", frame_id, ".txt"))

    def labels(self, frame_id):
        return read_labels(self.path("label_2", frame_id, ".txt"), types=KITTI_TYPES)

    def check_frame(self, frame_id, labels=True):
        """Every file of a frame there and readable, without decoding the image or the whole
        cloud: calibration and labels parsed, the scan's size a whole number of points and its
        first points' reflectance in [0, 1], the image's header read. The first problem raises,
        naming the file (and line)."""
        read_velodyne(self.path("velodyne", frame_id, ".bin"), max_points=SCAN_CHECK_POINTS)
        self.calib(frame_id)
        self.image_shape(frame_id)
        if labels:
            self.labels(frame_id)

    def has_labels(self, frame_id):
        return (self.part / "label_2" / f"{check_frame_id(frame_id)}.txt").is_file()

    def check_labelled(self, ids, what):
        """Every frame of `ids` with a label file, said before hours of work that would stop at the
        first without one: FileNotFoundError naming `what` needs them, how many lack one and the first."""
        missing = [f for f in ids if not self.has_labels(f)]
        if missing:
            hint = "; KITTI's testing/ has no labels" if self.part.name == "testing" else ""
            raise FileNotFoundError(f"{what}: {len(missing)} of its {len(ids)} frame(s) without a label file in "
                                    f"{self.part / 'label_2'} (first: {missing[0]}{hint})")

    def image_shape(self, frame_id):
        """(H, W) of image_2 without decoding the whole picture."""
        path = self.path("image_2", frame_id, ".png")
        header = path.read_bytes()[:24]
        if header[:8] == b"\x89PNG\r\n\x1a\n" and len(header) == 24:
            return int.from_bytes(header[20:24], "big"), int.from_bytes(header[16:20], "big")
        return self.image(frame_id).shape[:2]
