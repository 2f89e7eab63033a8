"""Point cloud -> voxels (VoxelNet 2.1.1): group, sample at most T, augment with offsets to the mean."""
import numpy as np

from .config import grid_shape, range_min, voxel_size


def voxelize(points, config, rng=None):
    """dict with `features` (K, T, 7) float32 [x, y, z, r, x-vx, y-vy, z-vz], `coords` (K, 3)
    int32 voxel indices (z, y, x), `num_points` (K,) int32. Points outside the range are
    dropped; voxels with more than T points keep T chosen at random; padded rows are zero."""
    rng = np.random.default_rng(0) if rng is None else rng
    T = config["max_points_per_voxel"]
    D, H, W = grid_shape(config)
    points = np.asarray(points, dtype=np.float32).reshape(-1, 4)
    idx = np.floor((points[:, :3] - range_min(config)) / voxel_size(config)).astype(np.int64)
    inside = np.all((idx >= 0) & (idx < np.array([W, H, D])), axis=1)
    points, idx = points[inside], idx[inside]
    order = rng.permutation(len(points))                     # random choice of the T kept points
    points, idx = points[order], idx[order]
    key = (idx[:, 2] * H + idx[:, 1]) * W + idx[:, 0]
    voxel_keys, first, inverse, counts = np.unique(key, return_index=True, return_inverse=True, return_counts=True)
    sort = np.argsort(inverse, kind="stable")
    rank = np.empty(len(points), dtype=np.int64)
    rank[sort] = np.arange(len(points)) - np.repeat(np.cumsum(counts) - counts, counts)
    keep = rank < T
    num_points = np.minimum(counts, T)
    big = num_points >= config["min_points_per_voxel"]
    features = np.zeros((len(voxel_keys), T, 7), dtype=np.float32)
    features[inverse[keep], rank[keep], :4] = points[keep]
    mean = features[:, :, :3].sum(1) / np.maximum(num_points, 1)[:, None]
    features[:, :, 4:] = np.where(np.arange(T)[None, :, None] < num_points[:, None, None],
                                  features[:, :, :3] - mean[:, None], 0)
    coords = idx[first][:, ::-1].astype(np.int32)            # (z, y, x)
    return {"features": features[big], "coords": coords[big], "num_points": num_points[big].astype(np.int32)}
