"""VoxelNet's layers in Keras 3 (TensorFlow backend), channels-last.

Convolutions pad explicitly and symmetrically, as the paper writes them (Keras "same"
with stride 2 pads 0 before and 1 after, which shifts every output cell). On a CPU their
kernel gradients are computed as one matrix product per kernel offset, which is exact and
avoids oneDNN's bf16 Conv3D weight-gradient kernels (they crash at the paper grid on AMX
CPUs); on a GPU TensorFlow's own (cuDNN) gradients run.
"""
import itertools

from .backend import tf
from keras import layers


def matmul_kernel_gradients_needed():
    """The matmul kernel gradients are a CPU workaround: used only where no GPU is visible."""
    return not tf.config.list_physical_devices("GPU")


class BatchNorm(layers.Layer):
    """BatchNorm over the last axis, statistics in float32 (float64 for float64 input) over
    every other axis (for the VFE, a flat list of real points, so padding never enters them).

    Training normalises by the batch's statistics and updates the moving averages (frozen epochs,
    `train.batchnorm_frozen_after_epoch`, train with training=False: the moving averages). Inference
    (and validation, which must see what inference sees) uses `inference_statistics`: "frame",
    each input's own statistics (what training with micro-batches of one frame sees; nothing is
    updated), or "moving", the moving averages."""

    def __init__(self, momentum=0.99, epsilon=1e-3, inference_statistics="frame", **kwargs):
        super().__init__(**kwargs)
        self.momentum, self.epsilon, self.inference_statistics = momentum, epsilon, inference_statistics

    def build(self, input_shape):
        c = input_shape[-1]
        self.gamma = self.add_weight(shape=(c,), initializer="ones", name="gamma")
        self.beta = self.add_weight(shape=(c,), initializer="zeros", name="beta")
        # under tf.distribute each replica updates them from its own frame; the copies keep the mean
        self.moving_mean = self.add_weight(shape=(c,), initializer="zeros", trainable=False, name="moving_mean",
                                           aggregation="mean")
        self.moving_var = self.add_weight(shape=(c,), initializer="ones", trainable=False, name="moving_var",
                                          aggregation="mean")

    def call(self, x, training=False, background=None, background_count=None):
        """Normalised `x`. With `background` (rows standing for `background_count` copies each,
        the cells a sparse grid does not store), the statistics count those copies too and the
        normalised background comes back beside x: (y, y_background)."""
        if x.dtype == tf.float64:                          # exactness checks: no fused kernel
            return self.composed(x, training, background, background_count)
        if background is None:
            return self.fused(x, training)
        if training:                                       # the gradient must see the combined statistics
            return self.composed(x, training, background, background_count)
        return self.fused_with_background(x, background, background_count)

    def composed(self, x, training, background=None, background_count=None):
        """Plain TensorFlow ops: float64 checks, and training on a sparse grid."""
        stats = tf.float64 if x.dtype == tf.float64 else tf.float32
        x32 = tf.cast(x, stats)
        axes = list(range(len(x.shape) - 1))
        if background is not None:
            bg32 = tf.cast(background, stats)
            bg_axes = list(range(len(background.shape) - 1))
            count = tf.cast(background_count, stats)
        if not (training or self.inference_statistics == "frame"):
            mean, var = tf.cast(self.moving_mean, stats), tf.cast(self.moving_var, stats)
        elif background is None:
            mean, var = tf.nn.moments(x32, axes=axes)
        else:
            n = tf.cast(tf.size(x32) // x.shape[-1], stats) + count * tf.cast(
                tf.size(bg32) // background.shape[-1], stats)
            mean = (tf.reduce_sum(x32, axes) + count * tf.reduce_sum(bg32, bg_axes)) / n
            var = (tf.reduce_sum(tf.square(x32 - mean), axes) +
                   count * tf.reduce_sum(tf.square(bg32 - mean), bg_axes)) / n
        if training:
            self.update_averages(mean, var)
        scale = tf.math.rsqrt(var + self.epsilon) * tf.cast(self.gamma, stats)
        shift = tf.cast(self.beta, stats) - mean * scale
        y = tf.cast(x32 * scale + shift, x.dtype)
        if background is None:
            return y
        return y, tf.cast(bg32 * scale + shift, background.dtype)

    def update_averages(self, mean, var):
        for average, value in ((self.moving_mean, mean), (self.moving_var, var)):
            average.assign(tf.cast(self.momentum * tf.cast(average, value.dtype) + (1 - self.momentum) * value,
                                   average.dtype))

    def fused(self, x, training):
        """The same through TensorFlow's fused kernel (float32 statistics of bf16/fp16 input in
        one pass; a fifth of the time of the composed ops on the RPN's maps): x as (1, 1, n, C)."""
        flat = tf.reshape(x, [1, 1, -1, x.shape[-1]])
        if training or self.inference_statistics == "frame":
            y, mean, var = self._fused(flat, training=True)
            if training:
                self.update_averages(mean, var)
        else:
            y, _, _ = self._fused(flat, self.moving_mean, self.moving_var)
        return tf.reshape(y, tf.shape(x))

    def fused_with_background(self, x, background, background_count):
        """Inference on a sparse grid: the stored cells' statistics from the fused kernel, joined
        with the background's (Chan's parallel formula), then one fused normalisation."""
        flat = tf.reshape(x, [1, 1, -1, x.shape[-1]])
        bg = tf.cast(tf.reshape(background, [-1, background.shape[-1]]), tf.float32)
        if self.inference_statistics == "frame":
            _, mean_x, var_x = self._fused(flat, training=True)
            n_x = tf.cast(tf.shape(flat)[2], tf.float32)
            n_bg = tf.cast(background_count * tf.shape(bg)[0], tf.float32)
            mean_bg, var_bg = tf.nn.moments(bg, axes=[0])
            n = n_x + n_bg
            mean = (n_x * mean_x + n_bg * mean_bg) / n
            var = (n_x * (var_x + tf.square(mean_x - mean)) + n_bg * (var_bg + tf.square(mean_bg - mean))) / n
        else:
            mean, var = tf.cast(self.moving_mean, tf.float32), tf.cast(self.moving_var, tf.float32)
        y, _, _ = self._fused(flat, mean, var)
        scale = tf.math.rsqrt(var + self.epsilon) * tf.cast(self.gamma, tf.float32)
        y_bg = (bg - mean) * scale + tf.cast(self.beta, tf.float32)
        return tf.reshape(y, tf.shape(x)), tf.cast(tf.reshape(y_bg, tf.shape(background)), background.dtype)

    def _fused(self, flat, mean=None, var=None, training=False):
        """TensorFlow's fused kernel; with `training`, its own statistics: the mean and the (biased)
        variance (the kernel returns the unbiased one)."""
        gamma, beta = tf.cast(self.gamma, tf.float32), tf.cast(self.beta, tf.float32)
        given = tf.constant([], tf.float32)         # the kernel's own statistics, in training
        y, mean, var, *_ = tf.raw_ops.FusedBatchNormV3(
            x=flat, scale=gamma, offset=beta, mean=given if training else tf.cast(mean, tf.float32),
            variance=given if training else tf.cast(var, tf.float32), epsilon=self.epsilon, is_training=training)
        if training:
            n = tf.cast(tf.shape(flat)[2], tf.float32)
            return y, mean, var * (n - 1) / tf.maximum(n, 2.0)
        return y, mean, var


class VFE(layers.Layer):
    """VFE(cin, cout): point-wise Linear(cin -> cout/2) + BN + ReLU, element-wise max over the
    voxel's points, the max concatenated to every point (VoxelNet 2.1.1). Works on the flat
    list of real points (`voxel_of`: each point's voxel), so padding costs nothing."""

    def __init__(self, units, concat=True, bn_statistics="frame", **kwargs):
        super().__init__(**kwargs)
        self.concat = concat
        self.linear = layers.Dense(units, use_bias=False, dtype=self.dtype_policy)
        self.bn = BatchNorm(inference_statistics=bn_statistics, dtype=self.dtype_policy)

    def call(self, points, voxel_of, n_voxels, training=False):
        h = tf.nn.relu(self.bn(self.linear(points), training=training))
        pooled = tf.math.unsorted_segment_max(h, voxel_of, n_voxels)   # every voxel has a point
        if not self.concat:
            return pooled
        return tf.concat([h, tf.gather(pooled, voxel_of)], -1)


def _kernel_gradient(x, dy, kernel_shape, strides):
    """dW[k] = sum over output cells o of x[o * stride + k] (outer) dy[o]: one matmul per 2D
    offset; in 3D the three depth offsets are stacked along channels first (a third of the
    reads of a matmul per 3D offset, and no strided slice per offset)."""
    rank = len(strides)
    cin, cout = kernel_shape[-2], kernel_shape[-1]
    out = tf.shape(dy)[1:1 + rank]
    dy_flat = tf.reshape(dy, [-1, cout])
    if rank == 3:
        kz = kernel_shape[0]
        x = tf.concat([tf.strided_slice(x, [0, o, 0, 0, 0], [tf.shape(x)[0], o + (out[0] - 1) * strides[0] + 1,
                                                            tf.shape(x)[2], tf.shape(x)[3], cin],
                                        [1, strides[0], 1, 1, 1]) for o in range(kz)], -1)
        plane_strides, plane_out, plane_kernel = strides[1:], out[1:], kernel_shape[1:3]
        channels = kz * cin
    else:
        plane_strides, plane_out, plane_kernel, channels = strides, out, kernel_shape[:2], cin
    parts = []
    for oy, ox in itertools.product(range(plane_kernel[0]), range(plane_kernel[1])):
        window = x[..., oy:oy + (plane_out[0] - 1) * plane_strides[0] + 1:plane_strides[0],
                   ox:ox + (plane_out[1] - 1) * plane_strides[1] + 1:plane_strides[1], :]
        parts.append(tf.matmul(tf.reshape(window, [-1, channels]), dy_flat, transpose_a=True))
    grads = tf.stack(parts)                                         # (ky*kx, [kz*]cin, cout)
    if rank == 3:
        grads = tf.transpose(tf.reshape(grads, [plane_kernel[0], plane_kernel[1], kz, cin, cout]), [2, 0, 1, 3, 4])
    return tf.reshape(grads, kernel_shape)


def _conv_nd(x, kernel, strides, matmul_gradient, padding=None):
    """Convolution (2D or 3D) of `x` zero-padded by `padding` per spatial axis (default none), as
    a VALID convolution of the padded copy (TensorFlow's EXPLICIT-padding input gradient runs
    about 250x slower on a CPU); with `matmul_gradient` its kernel gradient is computed by
    matmuls (above), else by TensorFlow."""
    rank = len(kernel.shape) - 2
    conv = tf.nn.conv3d if rank == 3 else tf.nn.conv2d
    full_strides = [1, *strides, 1]
    x = tf.pad(x, [[0, 0], *[[p, p] for p in (padding or (0,) * rank)], [0, 0]])
    if not matmul_gradient:
        return conv(x, kernel, strides=full_strides, padding="VALID")

    @tf.custom_gradient
    def run(x, kernel):
        y = conv(x, kernel, strides=full_strides, padding="VALID")

        def grad(dy):
            backprop = tf.raw_ops.Conv3DBackpropInputV2 if rank == 3 else tf.raw_ops.Conv2DBackpropInput
            dx = backprop(input_sizes=tf.shape(x), filter=kernel, out_backprop=dy,
                          strides=full_strides, padding="VALID")
            return dx, tf.cast(_kernel_gradient(x, dy, kernel.shape, strides), kernel.dtype)

        return y, grad

    return run(x, kernel)


class ConvBNReLU(layers.Layer):
    """Conv(cout, k=3, stride, symmetric pad) + BatchNorm + ReLU, 2D or 3D. `matmul_gradient`:
    kernel gradients by matmuls (default: where no GPU is visible)."""

    def __init__(self, filters, strides, padding, bn_statistics="frame", matmul_gradient=None, **kwargs):
        super().__init__(**kwargs)
        self.filters, self.strides, self.padding = filters, tuple(strides), tuple(padding)
        self.matmul_gradient = matmul_kernel_gradients_needed() if matmul_gradient is None else matmul_gradient
        self.bn = BatchNorm(inference_statistics=bn_statistics)

    def build(self, input_shape):
        rank = len(self.strides)
        self.kernel = self.add_weight(shape=(3,) * rank + (input_shape[-1], self.filters),
                                      initializer="he_normal", name="kernel")

    def call(self, x, training=False, background=None, columns=None):
        """Dense: x (B, [D,] H, W, C). On stored columns (columns.py; padding 1 in y and x, the
        stride the columns were made for): x (N, [D,] C) stored columns and their `background`
        ([D,] C) -> both, convolved."""
        if columns is not None:
            return self.call_columns(x, background, columns, training)
        y = _conv_nd(x, tf.cast(self.kernel, x.dtype), self.strides, self.matmul_gradient, self.padding)
        return tf.nn.relu(self.bn(y, training=training))

    def call_columns(self, x, background, columns, training):
        """Each output column gathers its 9 neighbour columns (stored, background or zero
        padding), all depths: one matmul with the kernel as a matrix (in 3D laid out along
        depth, `depth_kernel`) gives every output depth. The background goes through the same
        arithmetic."""
        if self.padding[-2:] != (1, 1):
            raise ValueError("stored columns need padding 1 in y and x")
        rows = tf.concat([x, background[None], tf.zeros_like(background)[None]], 0)    # (N + 2, [D,] C)
        kernel = (self.depth_kernel(x.shape[1], x.dtype) if len(self.strides) == 3
                  else tf.reshape(tf.cast(self.kernel, x.dtype), [-1, self.filters]))   # rows (ky, kx, C)
        out_shape = [-1, kernel.shape[1] // self.filters, self.filters] if len(self.strides) == 3 else [-1, self.filters]

        def convolve(neighbours):
            window = tf.reshape(tf.gather(rows, neighbours), [-1, kernel.shape[0]])
            return tf.reshape(tf.matmul(window, kernel), out_shape)

        n = tf.shape(x)[0]
        y, y_background = self.bn(convolve(columns.neighbours), training=training,
                                  background=convolve(tf.fill([1, 9], n))[0],
                                  background_count=columns.background_count)
        return tf.nn.relu(y), tf.nn.relu(y_background)

    def depth_kernel(self, depth, dtype):
        """The 3 x 3 x 3 kernel as a (9 * D * C, D' * F) matrix: output depth d takes kernel
        depth k from input depth d * stride + k - pad (zero where that is padding)."""
        stride, pad = self.strides[0], self.padding[0]
        out_depth = (depth + 2 * pad - 3) // stride + 1
        kernel = tf.transpose(tf.cast(self.kernel, dtype), [1, 2, 0, 3, 4])             # (ky, kx, kz, C, F)
        padded = depth + 2 * pad
        per_output = [tf.pad(kernel, [[0, 0], [0, 0], [d * stride, padded - 3 - d * stride], [0, 0], [0, 0]])
                      [:, :, pad:pad + depth] for d in range(out_depth)]
        return tf.reshape(tf.stack(per_output, -2), [9 * depth * kernel.shape[3], out_depth * self.filters])


class PatchDeconvBNReLU(layers.Layer):
    """Transposed convolution with kernel == stride and no padding (each input cell paints its
    own k x k patch), as one matmul and depth_to_space; then BatchNorm + ReLU (on the patches
    before they are laid out: the same values per channel, so the same statistics)."""

    def __init__(self, filters, stride, bn_statistics="frame", **kwargs):
        super().__init__(**kwargs)
        self.filters, self.stride = filters, stride
        self.linear = layers.Dense(filters * stride * stride, use_bias=False)
        self.bn = BatchNorm(inference_statistics=bn_statistics)

    def call(self, x, training=False, patches=False):
        """(B, h s, w s, F); with `patches`, the same values before depth_to_space, (B, h, w, s s F),
        for a pointwise layer that can be applied first (the RPN's heads)."""
        y = self.linear(x)
        shape = tf.shape(y)
        y = tf.reshape(y, [shape[0], shape[1], shape[2] * self.stride ** 2, self.filters])
        y = tf.reshape(tf.nn.relu(self.bn(y, training=training)), shape)
        return y if patches else tf.nn.depth_to_space(y, self.stride)


class SparseConv3DBNReLU(layers.Layer):
    """The first middle layer, Conv3D(cin -> cout, 3, stride (2,1,1), pad (1,1,1)), applied to
    the sparse voxel features before they are scattered: every voxel adds feature @ W[k] to the
    27 output cells it reaches. The result equals the dense Conv3D of the scattered grid, at
    about 1% of its cost, and needs no Conv3D kernel gradient. BatchNorm + ReLU follow."""

    def __init__(self, filters, grid, strides=(2, 1, 1), padding=(1, 1, 1), bn_statistics="frame", **kwargs):
        super().__init__(**kwargs)
        self.filters, self.grid, self.strides, self.padding = filters, tuple(grid), strides, padding
        self.out_grid = tuple((g + 2 * p - 3) // s + 1 for g, p, s in zip(grid, padding, strides))
        self.bn = BatchNorm(inference_statistics=bn_statistics)

    def build(self, input_shape):
        self.kernel = self.add_weight(shape=(3, 3, 3, input_shape[-1], self.filters),
                                      initializer="he_normal", name="kernel")

    def scatter_indices(self, coords, voxel_mask):
        """(B, K, 27, 4) output cell [b, z, y, x] of each voxel and kernel offset, and validity."""
        offsets = tf.constant(list(itertools.product(range(3), repeat=3)), tf.int32)   # (27, 3)
        shifted = coords[:, :, None, :] + tf.constant(self.padding, tf.int32) - offsets  # (B, K, 27, 3)
        strides = tf.constant(self.strides, tf.int32)
        out = shifted // strides
        valid = tf.reduce_all((shifted % strides == 0) & (out >= 0) & (out < tf.constant(self.out_grid)), -1)
        valid &= voxel_mask[:, :, None]
        batch = tf.broadcast_to(tf.range(tf.shape(coords)[0])[:, None, None, None],
                                tf.concat([tf.shape(out)[:3], [1]], 0))
        return tf.concat([batch, out], -1), valid

    def call(self, features, coords, voxel_mask, training=False, columns=None):
        """Dense (B, D', H, W, cout); or on stored columns (columns.py): those
        (N, D', cout) and the background (D', cout)."""
        if columns is None:
            return tf.nn.relu(self.bn(self.convolve(features, coords, voxel_mask), training=training))
        depth = self.out_grid[0]
        index, contrib = self.contributions(features, coords, voxel_mask)
        column = tf.gather_nd(columns.cell_map, tf.gather(index, [0, 2, 3], axis=1))
        x = tf.math.unsorted_segment_sum(contrib, column * depth + index[:, 1], tf.shape(columns.index)[0] * depth)
        x = tf.reshape(x, [-1, depth, self.filters])
        y, y_background = self.bn(x, training=training, background=tf.zeros([depth, self.filters], x.dtype),
                                  background_count=columns.background_count)
        return tf.nn.relu(y), tf.nn.relu(y_background)

    def contributions(self, features, coords, voxel_mask):
        """Each voxel's feature @ W[k] and the output cell [b, z, y, x] it adds to (kept ones)."""
        cin = features.shape[-1]
        kernel = tf.cast(tf.reshape(tf.transpose(self.kernel, [3, 0, 1, 2, 4]), [cin, 27 * self.filters]),
                         features.dtype)
        contrib = tf.reshape(tf.matmul(features, kernel), tf.concat([tf.shape(features)[:2], [27, self.filters]], 0))
        index, valid = self.scatter_indices(coords, voxel_mask)
        return tf.boolean_mask(index, valid), tf.boolean_mask(contrib, valid)

    def convolve(self, features, coords, voxel_mask):
        """The convolution alone: (B, K, cin) voxel features -> dense (B, D', H, W, cout)."""
        shape = tf.concat([[tf.shape(features)[0]], self.out_grid, [self.filters]], 0)
        return tf.scatter_nd(*self.contributions(features, coords, voxel_mask), shape)
