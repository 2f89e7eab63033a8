"""The middle layers' grid as one background column plus the stored columns.

After the first middle layer every cell that no voxel reaches holds the same vector
ReLU(BN(0)), and a 3x3x3 convolution of a constant region gives another constant. So each
layer's output is stored as the (y, x) columns where it can differ from the background, each
with all its depths, plus one background column (D, C) that stands for every other column:
layer i (from 0) differs within i + 1 cells of a voxel, and, from the zero padding, within i
cells of the grid's edge (the first layer scatters exactly). Exact, not approximate. The RPN's
first block (2D, its first convolution at stride 2) and its up-sampling convolution continue
the same way (`next_columns`), until the second block needs the whole map."""
import math
from typing import NamedTuple

from .backend import tf


class Columns(NamedTuple):
    """One layer's stored columns."""
    index: tf.Tensor             # (N, 3) int32: b, y, x of each stored column
    neighbours: tf.Tensor        # (N, 9) int32: the previous layer's rows at (dy, dx), row-major;
                                 # its N_prev is its background, N_prev + 1 zero padding (None for layer 0)
    cell_map: tf.Tensor          # (B, H, W) int32: row of each column, N where it is background
    background_count: tf.Tensor  # int32: columns the background stands for


def layer_columns(coords, voxel_mask, grid_hw, layers):
    """The stored columns of each of `layers` 3x3-in-(y, x) layers, for voxels `coords`
    (B, K, 3) (z, y, x) where `voxel_mask` (B, K)."""
    H, W = grid_hw
    B = tf.shape(coords)[0]
    voxels = tf.boolean_mask(coords, voxel_mask)                           # (V, 3)
    batch = tf.boolean_mask(tf.broadcast_to(tf.range(B)[:, None], tf.shape(voxel_mask)), voxel_mask)
    near = tf.scatter_nd(tf.stack([batch, voxels[:, 1], voxels[:, 2]], 1),
                         tf.ones_like(batch, tf.float32), [B, H, W])[..., None]
    y, x = tf.range(H)[:, None], tf.range(W)[None, :]
    sets = []
    for i in range(layers):
        near = tf.nn.max_pool2d(near, 3, 1, "SAME")                        # one cell further per layer
        edge = (y < i) | (y >= H - i) | (x < i) | (x >= W - i)
        index = tf.cast(tf.where((near[..., 0] > 0) | edge[None]), tf.int32)
        n = tf.shape(index)[0]
        cell_map = tf.tensor_scatter_nd_update(tf.fill([B, H, W], n), index, tf.range(n))
        neighbours = neighbour_rows(index, sets[-1]) if sets else None
        sets.append(Columns(index, neighbours, cell_map, B * H * W - n))
    return sets


def next_columns(previous, stride=1):
    """The stored columns of a 2D 3x3 layer (padding 1, `stride`) that reads `previous`'s: the
    cells whose window reaches a stored column or the zero padding (the RPN's first block)."""
    B = tf.shape(previous.cell_map)[0]
    differs = tf.cast(previous.cell_map != tf.shape(previous.index)[0], tf.float32)[..., None]
    differs = tf.nn.max_pool2d(tf.pad(differs, [[0, 0], [1, 1], [1, 1], [0, 0]], constant_values=1.0),
                               3, stride, "VALID")[..., 0]
    H, W = tf.shape(differs)[1], tf.shape(differs)[2]
    index = tf.cast(tf.where(differs > 0), tf.int32)
    n = tf.shape(index)[0]
    cell_map = tf.tensor_scatter_nd_update(tf.fill([B, H, W], n), index, tf.range(n))
    return Columns(index, neighbour_rows(index, previous, stride), cell_map, B * H * W - n)


def neighbour_rows(index, previous, stride=1):
    """(N, 9) rows of `previous` at the 9 neighbours of each column (its 3x3 window at `stride`,
    by flat index into the previous map, padded all round with the zero row)."""
    B, H, W = (tf.shape(previous.cell_map)[i] for i in range(3))
    n_previous = tf.shape(previous.index)[0]
    padded = tf.reshape(tf.pad(previous.cell_map, [[0, 0], [1, 1], [1, 1]], constant_values=n_previous + 1), [-1])
    centre = (index[:, 0] * (H + 2) + index[:, 1] * stride + 1) * (W + 2) + index[:, 2] * stride + 1
    offsets = tf.stack([dy * (W + 2) + dx for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    return tf.gather(padded, centre[:, None] + offsets)


def to_dense(values, background, columns):
    """(N, ...) stored columns and the background (...) -> the grid (B, H, W, prod(...)), a
    column's depths folded into channels: every cell gathers its row (the background's for the
    columns not stored)."""
    width = math.prod(values.shape[1:])
    rows = tf.concat([tf.reshape(values, [-1, width]), tf.reshape(background, [1, width])], 0)
    return tf.gather(rows, columns.cell_map)
