"""VoxelNet (Zhou & Tuzel 2018, Fig. 2): feature learning network, convolutional middle
layers, region proposal network. Inputs are padded voxel batches; outputs the score map
(B, H/2, W/2, A) as logits and the regression map (B, H/2, W/2, 7A)."""
from .backend import tf
import keras
from keras import layers

from .anchors import anchors_per_cell
from .columns import layer_columns, next_columns, to_dense
from .config import grid_shape
from .layers import VFE, BatchNorm, ConvBNReLU, PatchDeconvBNReLU, SparseConv3DBNReLU
from .voxelize import point_features


class FeatureNet(layers.Layer):
    """VFE-1(7, 32) (7 + 3 with the centre offsets), VFE-2(32, 128), FC(128 -> 128) + BN + ReLU, max over points (2.1.1).
    Always float32: bfloat16's 8 mantissa bits would round the absolute coordinates to 0.5 m at
    64 m, more than a voxel and than the offsets to the voxel mean that carry the local shape."""

    def __init__(self, channels, bn_statistics="frame", **kwargs):
        super().__init__(dtype="float32", **kwargs)
        self.vfes = [VFE(c // 2, bn_statistics=bn_statistics, dtype=self.dtype_policy) for c in channels]
        self.fc = layers.Dense(channels[-1], use_bias=False, dtype=self.dtype_policy)
        self.bn = BatchNorm(inference_statistics=bn_statistics, dtype=self.dtype_policy)

    def call(self, features, point_mask, training=False):
        """features (B, K, T, F) with point_mask (B, K, T) -> (B, K, C); empty voxels give 0."""
        index = tf.where(point_mask)                                      # (P, 3): b, k, t
        points = tf.gather_nd(features, index)
        B, K = tf.shape(features)[0], tf.shape(features)[1]
        voxel_of = tf.cast(index[:, 0], tf.int32) * K + tf.cast(index[:, 1], tf.int32)
        x = points
        for vfe in self.vfes:
            x = vfe(x, voxel_of, B * K, training=training)
        x = tf.nn.relu(self.bn(self.fc(x), training=training))
        pooled = tf.math.unsorted_segment_max(x, voxel_of, B * K)
        pooled = tf.where(tf.reshape(tf.reduce_any(point_mask, -1), [-1, 1]), pooled, tf.zeros_like(pooled))
        return tf.reshape(pooled, [B, K, x.shape[-1]])


class MiddleLayers(layers.Layer):
    """Conv3D(128, 64, 3, (2,1,1), (1,1,1)); Conv3D(64, 64, 3, 1, (0,1,1)); Conv3D(64, 64, 3,
    (2,1,1), (1,1,1)); each + BN + ReLU; then (D, C) folded into channels (2.1.2).

    `mode` "sparse" computes them on the stored columns only (columns.py: exact, the same
    weights; the RPN's first block continues on them), "dense" on the whole grid."""

    def __init__(self, channels, grid, bn_statistics="frame", mode="sparse", **kwargs):
        super().__init__(**kwargs)
        self.mode = mode
        self.first = SparseConv3DBNReLU(channels[0], grid, bn_statistics=bn_statistics)
        self.rest = [ConvBNReLU(channels[1], (1, 1, 1), (0, 1, 1), bn_statistics),
                     ConvBNReLU(channels[2], (2, 1, 1), (1, 1, 1), bn_statistics)]

    def call(self, voxel_features, coords, voxel_mask, training=False):
        """The grid the RPN reads, (D, C) folded into channels: dense, (B, H, W, D * C); sparse,
        the last layer's stored columns (N, D * C), their background (D * C,) and Columns."""
        if self.mode == "sparse":
            sets = self.columns(coords, voxel_mask)
            x, background = self.first(voxel_features, coords, voxel_mask, training=training, columns=sets[0])
            for conv, columns in zip(self.rest, sets[1:]):
                x, background = conv(x, training=training, background=background, columns=columns)
            width = x.shape[1] * x.shape[2]
            return tf.reshape(x, [-1, width]), tf.reshape(background, [width]), sets[-1]
        x = self.first(voxel_features, coords, voxel_mask, training=training)
        for conv in self.rest:
            x = conv(x, training=training)
        b, d, h, w, c = (tf.shape(x)[i] for i in range(5))
        x = tf.transpose(x, [0, 2, 3, 1, 4])                               # (B, H, W, D, C)
        return tf.reshape(x, [b, h, w, x.shape[3] * x.shape[4]])

    def columns(self, coords, voxel_mask):
        """Each layer's stored columns (columns.py)."""
        return layer_columns(coords, voxel_mask, self.first.out_grid[1:], 1 + len(self.rest))


class RPN(layers.Layer):
    """Three blocks (a stride-2 conv, then stride-1 convs), each up-sampled to half the input
    and concatenated; 1x1 convs give the score and regression maps (Fig. 4)."""

    def __init__(self, blocks, up_channels, anchors_per_cell, bn_statistics="frame", **kwargs):
        super().__init__(**kwargs)
        self.blocks = [[ConvBNReLU(c, (2, 2), (1, 1), bn_statistics)] +
                       [ConvBNReLU(c, (1, 1), (1, 1), bn_statistics) for _ in range(n - 1)] for c, n in blocks]
        # Deconv(3, s1, p1) is a 3x3 'same' convolution; the others paint k x k patches.
        self.ups = [ConvBNReLU(up_channels, (1, 1), (1, 1), bn_statistics),
                    PatchDeconvBNReLU(up_channels, 2, bn_statistics), PatchDeconvBNReLU(up_channels, 4, bn_statistics)]
        # Start every anchor at probability 0.01 (RetinaNet's prior): nearly all anchors are
        # negative, so the first steps need not push 70,000 scores down from 0.5.
        self.score = layers.Conv2D(anchors_per_cell, 1, dtype="float32", name="score",
                                   bias_initializer=keras.initializers.Constant(-4.595))
        self.regression = layers.Conv2D(7 * anchors_per_cell, 1, dtype="float32", name="regression",
                                        kernel_initializer=keras.initializers.RandomNormal(stddev=0.001))

    def build(self, input_shape):
        head_input = (None, None, None, len(self.ups) * self.ups[0].filters)
        self.score.build(head_input)
        self.regression.build(head_input)

    def call(self, x, training=False, background=None, columns=None):
        """x: the folded grid (B, H, W, C); or, from sparse middle layers, its stored columns
        (N, C) with their `background` (C,) and `columns`: the first block and its up-sampling
        convolution then run on stored columns too (columns.next_columns), exact."""
        outputs, blocks = [], list(zip(self.blocks, self.ups))
        if columns is not None:
            (block, up), blocks = blocks[0], blocks[1:]
            sets = self.columns(columns)
            for conv, stored in zip(block, sets):
                x, background = conv(x, training=training, background=background, columns=stored)
            up_x, up_background = up(x, training=training, background=background, columns=sets[-1])
            outputs.append((up_x, up_background, sets[-1]))
            x = to_dense(x, background, sets[-2])
        for block, up in blocks:
            for conv in block:
                x = conv(x, training=training)
            outputs.append(up(x, training=training, patches=True) if isinstance(up, PatchDeconvBNReLU)
                           else up(x, training=training))
        return self.heads(outputs, [1] + [up.stride for up in self.ups[1:]])

    def columns(self, middle_columns):
        """The stored columns of the first block's convolutions and of its up-sampling."""
        sets = [middle_columns]
        for conv in self.blocks[0] + self.ups[:1]:
            sets.append(next_columns(sets[-1], conv.strides[0]))
        return sets[1:]

    def heads(self, outputs, strides):
        """The 1x1 score and regression convolutions of the concatenated up-sampled maps, as one
        matmul per map (the patch deconvolutions' before their depth_to_space, which then lays
        out 8A channels instead of 256; stored columns, with their background, before they are
        laid out), summed in float32: (B, H, W, A) and (B, H, W, 7A)."""
        kernel = tf.concat([self.score.kernel, self.regression.kernel], -1)[0, 0]         # (3 * up, 8A)
        bias = tf.cast(tf.concat([self.score.bias, self.regression.bias], 0), tf.float32)
        channels = [up.filters for up in self.ups]
        y = bias
        for o, k, stride, c in zip(outputs, tf.split(kernel, channels, axis=0), strides, channels):
            if isinstance(o, tuple):                       # stored columns (N, C), background (C,), Columns
                rows, background, stored = o
                k = tf.cast(k, rows.dtype)
                y = y + to_dense(tf.cast(tf.matmul(rows, k), tf.float32),
                                 tf.cast(tf.matmul(background[None], k)[0], tf.float32), stored)
                continue
            part = tf.cast(tf.matmul(tf.reshape(o, [-1, c]), tf.cast(k, o.dtype)), tf.float32)
            shape = tf.shape(o)
            part = tf.reshape(part, tf.concat([shape[:3], [stride * stride * kernel.shape[1]]], 0))
            y = y + (tf.nn.depth_to_space(part, stride) if stride > 1 else part)
        return y[..., :self.score.filters], y[..., self.score.filters:]


class VoxelNet(keras.Model):
    def __init__(self, config, **kwargs):
        super().__init__(**kwargs)
        self.config = config
        # BatchNorm statistics at inference and validation: each frame's own or the moving averages
        bn = config["inference"]["batchnorm"]
        self.feature_net = FeatureNet(config["vfe_channels"], bn)
        self.middle = MiddleLayers(config["middle_channels"], grid_shape(config), bn, config["middle"])
        self.rpn = RPN(config["rpn"]["blocks"], config["rpn"]["up_channels"], anchors_per_cell(config), bn)

    def call(self, inputs, training=False):
        features, coords, num_points = inputs["features"], inputs["coords"], inputs["num_points"]
        T = features.shape[2]
        point_mask = tf.range(T)[None, None, :] < num_points[..., None]    # (B, K, T)
        voxel_mask = num_points > 0
        voxel_features = self.feature_net(tf.cast(features, tf.float32), point_mask, training=training)
        voxel_features = tf.cast(voxel_features, self.compute_dtype)
        return self.region_proposals(self.middle(voxel_features, coords, voxel_mask, training=training), training)

    def region_proposals(self, grid, training=False):
        """The RPN on the middle layers' output as they hand it over (dense, or stored columns)."""
        if self.middle.mode == "sparse":
            rows, background, columns = grid
            return self.rpn(rows, training=training, background=background, columns=columns)
        return self.rpn(grid, training=training)


def build_model(config, batch_size=1, voxels=64):
    """A built VoxelNet (weights created by one call on an empty batch)."""
    model = VoxelNet(config)
    T = config["max_points_per_voxel"]
    model({"features": tf.zeros((batch_size, voxels, T, point_features(config))), "coords": tf.zeros((batch_size, voxels, 3), tf.int32),
           "num_points": tf.zeros((batch_size, voxels), tf.int32)})
    return model
