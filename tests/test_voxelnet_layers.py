"""The fast layers against the plain TensorFlow reference they replace (fp32, small sizes)."""
import os

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
import numpy as np
import pytest
import tensorflow as tf

from voxelnet_keras.layers import BatchNorm, ConvBNReLU, SparseConv3DBNReLU, _conv_nd, matmul_kernel_gradients_needed
from voxelnet_keras.loss import voxelnet_loss
from voxelnet_keras.config import load_config


@pytest.mark.parametrize("shape,kernel,strides", [((2, 7, 9, 11, 5), (3, 3, 3, 5, 4), (2, 1, 1)),
                                                 ((1, 5, 8, 8, 3), (3, 3, 3, 3, 6), (1, 1, 1)),
                                                 ((2, 10, 12, 4), (3, 3, 4, 5), (2, 2)),
                                                 ((1, 9, 9, 4), (3, 3, 4, 4), (1, 1))])
@pytest.mark.parametrize("matmul_gradient", [True, False])
def test_conv_gradients_equal_tensorflow(shape, kernel, strides, matmul_gradient):
    rng = np.random.default_rng(0)
    x = tf.constant(rng.normal(size=shape), tf.float32)
    k = tf.constant(rng.normal(size=kernel), tf.float32)
    conv = tf.nn.conv3d if len(kernel) == 5 else tf.nn.conv2d
    with tf.GradientTape(persistent=True) as tape:
        tape.watch([x, k])
        ours = _conv_nd(x, k, strides, matmul_gradient)
        ref = conv(x, k, strides=[1, *strides, 1], padding="VALID")
        weights = tf.constant(rng.normal(size=ref.shape), tf.float32)
        l_ours, l_ref = tf.reduce_sum(ours * weights), tf.reduce_sum(ref * weights)
    np.testing.assert_allclose(ours.numpy(), ref.numpy(), atol=1e-4)
    for a, b in zip(tape.gradient(l_ours, [x, k]), tape.gradient(l_ref, [x, k])):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-4, atol=1e-3)


def test_sparse_first_layer_equals_dense_conv3d_of_scattered_grid():
    rng = np.random.default_rng(1)
    grid, cin, cout, K = (6, 9, 8), 5, 4, 30
    flat = rng.choice(np.prod(grid), K, replace=False)
    coords = np.stack(np.unravel_index(flat, grid), -1).astype(np.int32)[None]
    feats = tf.constant(rng.normal(size=(1, K, cin)), tf.float32)
    mask = tf.constant(np.arange(K)[None] < K - 3)                    # three padded voxels
    layer = SparseConv3DBNReLU(cout, grid)
    layer(feats, coords, mask)
    with tf.GradientTape(persistent=True) as tape:
        tape.watch(feats)
        dense_in = tf.scatter_nd(coords[0][: K - 3], feats[0][: K - 3], grid + (cin,))[None]
        padded = tf.pad(dense_in, [[0, 0], [1, 1], [1, 1], [1, 1], [0, 0]])
        dense = tf.nn.conv3d(padded, layer.kernel, strides=[1, 2, 1, 1, 1], padding="VALID")
        ours = layer.convolve(feats, tf.constant(coords), mask)
        w = tf.constant(rng.normal(size=dense.shape), tf.float32)
        l_ours, l_dense = tf.reduce_sum(ours * w), tf.reduce_sum(dense * w)
    assert ours.shape == dense.shape == (1, 3, 9, 8, cout)
    np.testing.assert_allclose(ours.numpy(), dense.numpy(), atol=1e-5)
    np.testing.assert_allclose(tape.gradient(l_ours, feats).numpy(), tape.gradient(l_dense, feats).numpy(), atol=1e-4)
    np.testing.assert_allclose(tape.gradient(l_ours, layer.kernel).numpy(),
                               tape.gradient(l_dense, layer.kernel).numpy(), atol=1e-4)


def test_loss_against_hand_computation():
    config = load_config("paper")
    logits = np.array([[2.0, -1.0, 0.5, 3.0]], np.float32).reshape(1, 1, 2, 2)
    labels = np.array([[1, 0, -1, 0]], np.int8)
    reg = np.zeros((1, 1, 2, 14), np.float32)
    targets = np.zeros((1, 4, 7), np.float32)
    targets[0, 0, 0] = 0.5                                           # |x| < 1: 0.5 x^2 = 0.125
    targets[0, 0, 3] = -2.0                                          # |x| >= 1: |x| - 0.5 = 1.5
    total, cls, reg_loss = voxelnet_loss(logits, reg.reshape(1, 1, 2, 14), labels, targets, config)
    p = 1 / (1 + np.exp(-np.array([2.0, -1.0, 0.5, 3.0])))
    expected_cls = 1.5 * -np.log(p[0]) / 1 + (-np.log(1 - p[1]) - np.log(1 - p[3])) / 2
    assert float(cls) == pytest.approx(expected_cls, rel=1e-5)
    assert float(reg_loss) == pytest.approx(0.125 + 1.5, rel=1e-6)
    assert float(total) == pytest.approx(expected_cls + 1.625, rel=1e-5)


def test_matmul_kernel_gradients_only_where_no_gpu():
    """The CPU workaround is chosen only without a GPU; asked for, either path is taken."""
    has_gpu = bool(tf.config.list_physical_devices("GPU"))
    assert matmul_kernel_gradients_needed() == (not has_gpu)
    assert ConvBNReLU(4, (1, 1), (1, 1)).matmul_gradient == (not has_gpu)
    assert ConvBNReLU(4, (1, 1), (1, 1), matmul_gradient=False).matmul_gradient is False


def test_batchnorm_frame_statistics_at_inference_leave_the_averages_alone():
    rng = np.random.default_rng(2)
    x = tf.constant(rng.normal(3.0, 2.0, size=(1, 5, 6, 4)), tf.float32)
    frame, moving = BatchNorm(inference_statistics="frame"), BatchNorm(inference_statistics="moving")
    for bn in (frame, moving):
        bn(x, training=True)                                        # one training step moves the averages
    averages = frame.moving_mean.numpy().copy()
    y = frame(x, training=False).numpy()
    np.testing.assert_allclose(y.mean((0, 1, 2)), 0, atol=1e-5)     # normalised by its own statistics
    np.testing.assert_allclose(frame.moving_mean.numpy(), averages)  # and nothing updated
    np.testing.assert_allclose(moving(x, training=False).numpy(),
                               (x.numpy() - moving.moving_mean.numpy()) / np.sqrt(moving.moving_var.numpy() + 1e-3),
                               rtol=1e-5, atol=1e-5)
