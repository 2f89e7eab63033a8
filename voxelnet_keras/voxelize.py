"""Point cloud -> voxels (VoxelNet 2.1.1): group, sample at most T, augment with offsets to the mean."""
import numpy as np

from .config import grid_shape, range_min, voxel_size

# `voxel_offsets` (config_keys: "mean", "centre"): each adds a point's (dx, dy, dz) from its voxel's point
# mean (VoxelNet 2.1.1) or from the voxel's centre (PointPillars' x_p, y_p; where in its voxel a point lies).


def point_features(config):
    """Width of a point's VFE input: x, y, z, r, then three per entry of `voxel_offsets`."""
    return 4 + 3 * len(offsets_of(config))


def offsets_of(config):
    """The config's `voxel_offsets`."""
    return config["voxel_offsets"]


def voxel_shapes(config):
    """The shape (None: the number of voxels K) and dtype of each of voxelize's arrays (it casts to these)."""
    return {"features": ((None, config["max_points_per_voxel"], point_features(config)), "float32"),
            "coords": ((None, 3), "int32"), "num_points": ((None,), "int32")}


def voxelize(points, config, rng=None):
    """dict with `features` (K, T, F) float32 [x, y, z, r, then each of `voxel_offsets`: x-vx,
    y-vy, z-vz from the voxel's mean (the paper's 7 features) or centre], `coords` (K, 3)
    int32 voxel indices (z, y, x), `num_points` (K,) int32. Points outside the range are
    dropped; voxels with more than T points keep T chosen at random; padded rows are zero."""
    rng = np.random.default_rng(0) if rng is None else rng
    T = config["max_points_per_voxel"]
    D, H, W = grid_shape(config)
    points = np.asarray(points, dtype=np.float32).reshape(-1, 4)
    idx = np.floor((points[:, :3] - range_min(config)) / voxel_size(config)).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < np.array([W, H, D])), axis=1)
    points, idx = points[inside], idx[inside]
    key = (idx[:, 2] * H + idx[:, 1]) * W + idx[:, 0]
    # one sort: by voxel, and in random order within a voxel (the random choice of the T kept)
    shift = 63 - int(D * H * W).bit_length()
    order = np.argsort((key << shift) | rng.integers(0, 1 << shift, len(key)))
    points, idx, key = points[order], idx[order], key[order]
    starts = np.r_[True, key[1:] != key[:-1]] if len(key) else np.zeros(0, bool)
    first = np.flatnonzero(starts)
    voxel = np.cumsum(starts) - 1                            # each point's voxel
    rank = np.arange(len(key)) - first[voxel]                # its place in the voxel
    keep = rank < T
    voxel, rank, kept = voxel[keep], rank[keep], points[keep]
    num_points = np.bincount(voxel, minlength=len(first))
    mean = np.stack([np.bincount(voxel, kept[:, a], len(first)) for a in range(3)], 1) / np.maximum(num_points, 1)[:, None]
    offsets = {"mean": lambda: kept[:, :3] - mean[voxel],        # computed only where the config asks
               "centre": lambda: kept[:, :3] - (range_min(config) + (idx[keep] + 0.5) * voxel_size(config))}
    features = np.zeros((len(first), T, point_features(config)), dtype=np.float32)
    features[voxel, rank, :4] = kept
    features[voxel, rank, 4:] = np.concatenate([offsets[o]() for o in offsets_of(config)], 1)
    coords = idx[first][:, ::-1]                             # (z, y, x)
    big = num_points >= config["min_points_per_voxel"]
    arrays = {"features": features[big], "coords": coords[big], "num_points": num_points[big]}
    return {k: arrays[k].astype(dtype, copy=False) for k, (_, dtype) in voxel_shapes(config).items()}
