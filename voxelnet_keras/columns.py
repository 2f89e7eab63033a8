"""The middle layers' grid as one background column plus the active columns (issue 14).

After the first middle layer every cell that no voxel reaches holds the same vector
ReLU(BN(0)), and a 3x3x3 convolution of a constant region gives another constant. So the grid
is stored as the (y, x) columns within reach of a voxel, each with all its depths, plus one
background column (D, C) that stands for every other column. Columns near the border are
stored too: the zero padding makes them differ from the background. Exact, not approximate."""
from typing import NamedTuple

from .backend import tf


class Columns(NamedTuple):
    index: tf.Tensor             # (N, 3) int32: b, y, x of each stored column
    neighbours: tf.Tensor        # (N, 9) int32: rows of [stored; background; zeros] at (dy, dx), row-major
    cell_map: tf.Tensor          # (B, H, W) int32: row of each column, N where it is background
    background_count: tf.Tensor  # int32: columns the background stands for


def active_columns(coords, voxel_mask, grid_hw, reach, border):
    """The columns within `reach` (Chebyshev, in cells) of a voxel or within `border` of the
    grid's edge, for voxels `coords` (B, K, 3) (z, y, x) where `voxel_mask` (B, K)."""
    H, W = grid_hw
    B = tf.shape(coords)[0]
    voxels = tf.boolean_mask(coords, voxel_mask)                           # (V, 3)
    batch = tf.boolean_mask(tf.broadcast_to(tf.range(B)[:, None], tf.shape(voxel_mask)), voxel_mask)
    occupied = tf.scatter_nd(tf.stack([batch, voxels[:, 1], voxels[:, 2]], 1),
                             tf.ones_like(batch, tf.float32), [B, H, W])
    size = 2 * reach + 1
    near = tf.nn.max_pool2d(occupied[..., None], size, 1, "SAME")[..., 0] > 0
    y, x = tf.range(H)[:, None], tf.range(W)[None, :]
    edge = (y < border) | (y >= H - border) | (x < border) | (x >= W - border)
    index = tf.cast(tf.where(near | edge[None]), tf.int32)                 # (N, 3)
    n = tf.shape(index)[0]
    cell_map = tf.tensor_scatter_nd_update(tf.fill([B, H, W], n), index, tf.range(n))
    padded = tf.pad(cell_map, [[0, 0], [1, 1], [1, 1]], constant_values=n + 1)
    neighbours = tf.stack([tf.gather_nd(padded, index + [0, 1 + dy, 1 + dx])
                           for dy in (-1, 0, 1) for dx in (-1, 0, 1)], 1)
    return Columns(index, neighbours, cell_map, B * H * W - n)


def to_dense(values, background, columns):
    """(N, D, C) stored columns and the (D, C) background -> the grid folded to (B, H, W, D * C):
    every cell gathers its row (the background's for the columns not stored)."""
    d, c = values.shape[1], values.shape[2]
    rows = tf.concat([tf.reshape(values, [-1, d * c]), tf.reshape(background, [1, d * c])], 0)
    return tf.gather(rows, columns.cell_map)
