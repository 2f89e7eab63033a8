"""The fast layers against the plain TensorFlow reference they replace (fp32, small sizes)."""
import os

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
import numpy as np
import pytest
import tensorflow as tf

import kitti
from kitti.frame import read_frame
from voxelnet_keras.layers import BatchNorm, ConvBNReLU, SparseConv3DBNReLU, _conv_nd, matmul_kernel_gradients_needed
from voxelnet_keras.loss import voxelnet_loss
from voxelnet_keras.config import load_config
from conftest import native_bf16


@pytest.mark.parametrize("shape,kernel,strides,padding", [((2, 7, 9, 11, 5), (3, 3, 3, 5, 4), (2, 1, 1), (1, 1, 1)),
                                                         ((1, 5, 8, 8, 3), (3, 3, 3, 3, 6), (1, 1, 1), (0, 1, 1)),
                                                         ((2, 10, 12, 4), (3, 3, 4, 5), (2, 2), (1, 1)),
                                                         ((1, 9, 9, 4), (3, 3, 4, 4), (1, 1), (1, 1)),
                                                         ((1, 9, 9, 4), (3, 3, 4, 4), (1, 1), None)])
@pytest.mark.parametrize("matmul_gradient", [True, False])
def test_conv_gradients_equal_tensorflow(shape, kernel, strides, padding, matmul_gradient):
    """Against TensorFlow's VALID convolution of the zero-padded input."""
    rng = np.random.default_rng(0)
    x = tf.constant(rng.normal(size=shape), tf.float32)
    k = tf.constant(rng.normal(size=kernel), tf.float32)
    conv = tf.nn.conv3d if len(kernel) == 5 else tf.nn.conv2d
    pads = [[0, 0], *[[p, p] for p in (padding or (0,) * (len(kernel) - 2))], [0, 0]]
    with tf.GradientTape(persistent=True) as tape:
        tape.watch([x, k])
        ours = _conv_nd(x, k, strides, matmul_gradient, padding)
        ref = conv(tf.pad(x, pads), k, strides=[1, *strides, 1], padding="VALID")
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


def test_focal_loss_against_hand_computation():
    """Sigmoid focal loss: sum over positives and negatives of -alpha_t (1 - p_t)^gamma log p_t, / N_pos."""
    config = load_config("paper")
    config["loss"].update(classification="focal", focal_alpha=0.25, focal_gamma=2.0)
    z = np.array([2.0, -1.0, 0.5, 3.0, -4.0])
    labels = np.array([[1, 0, -1, 0, 1]], np.int8)
    zeros = lambda *s: np.zeros(s, np.float32)
    _, cls, _ = voxelnet_loss(z.astype(np.float32).reshape(1, 1, 5, 1), zeros(1, 1, 5, 7), labels, zeros(1, 5, 7), config)
    p = 1 / (1 + np.exp(-z))
    pos = [0.25 * (1 - p[i]) ** 2 * -np.log(p[i]) for i in (0, 4)]
    neg = [0.75 * p[i] ** 2 * -np.log(1 - p[i]) for i in (1, 3)]
    assert float(cls) == pytest.approx((sum(pos) + sum(neg)) / 2, rel=1e-5)
    # a sure negative (p = 0.018) weighs far less than under eq. 1.8's BCE: (1 - p_t)^2 = 3e-4
    assert neg[0] / (0.75 * -np.log(1 - p[1])) == pytest.approx(p[1] ** 2)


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


def _dense_and_sparse(config_name, precision):
    """Two VoxelNets with the same weights, middle layers dense and sparse."""
    import keras
    from voxelnet_keras.model import build_model
    keras.mixed_precision.set_dtype_policy(precision)
    keras.utils.set_random_seed(0)
    models = {}
    for mode in ("dense", "sparse"):
        config = load_config(config_name)
        config["middle"] = mode
        models[mode] = build_model(config)
    models["sparse"].set_weights(models["dense"].get_weights())
    return config, models


@pytest.mark.slow
@pytest.mark.parametrize("frame", ["000000", "000001"])
def test_sparse_middle_layers_equal_dense(sample_root, frame):
    """Exact in float64: scores, boxes' regression, loss, and every kernel's gradient (training
    mode: batch statistics) on real frames, the middle layers and the RPN's first block on
    stored columns against the whole grid; the background columns never stored agree too."""
    import keras
    from voxelnet_keras.data import FrameSource
    try:
        config, models = _dense_and_sparse("small", "float64")
        example = FrameSource(sample_root, config).example(frame)
        inputs = {k: tf.constant(example[k][None]) for k in ("features", "coords", "num_points")}
        out = {}
        for mode, model in models.items():
            with tf.GradientTape() as tape:
                score, regression = model(inputs, training=True)
                loss = voxelnet_loss(score, regression, tf.constant(example["labels"][None]),
                                     tf.constant(example["residuals"][None]), config)[0]
            kernels = [v for v in model.trainable_weights if "kernel" in v.path]
            out[mode] = (score.numpy(), regression.numpy(), loss.numpy(), tape.gradient(loss, kernels))
    finally:
        keras.mixed_precision.set_dtype_policy("float32")
    (s_d, r_d, l_d, g_d), (s_s, r_s, l_s, g_s) = out["dense"], out["sparse"]
    np.testing.assert_allclose(s_s, s_d, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(r_s, r_d, rtol=1e-6, atol=1e-6)
    assert l_s == pytest.approx(l_d, rel=1e-9)
    assert len(g_d) == len(g_s) >= 8
    for a, b in zip(g_s, g_d):       # the VFE stays float32 (its reductions' order varies run to run)
        scale = (1e-9 if b.dtype == tf.float64 else 1e-5) * np.abs(b.numpy()).max()
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-6, atol=scale)


@pytest.mark.slow
def test_sparse_middle_layers_agree_with_dense_in_bf16_at_paper_grid(sample_root):
    """At the paper grid in bf16 (inference): the folded grid the RPN reads, and the scores, agree
    to bf16 rounding (on a CPU that computes bf16: emulated, the mean grid differed by 1.7% of its
    mean on a Skylake Xeon, 0.1% bounds it on AMX)."""
    native_bf16()
    import keras
    from voxelnet_keras.columns import to_dense
    from voxelnet_keras.data import FrameSource
    try:
        config, models = _dense_and_sparse("paper", "mixed_bfloat16")
        example = FrameSource(sample_root, config).example("000001")
        grids, scores = {}, {}
        for mode, model in models.items():
            point_mask = tf.range(example["features"].shape[1])[None, None] < example["num_points"][None, :, None]
            voxels = model.feature_net(tf.constant(example["features"][None]), point_mask)
            grid = model.middle(tf.cast(voxels, "bfloat16"), tf.constant(example["coords"][None]),
                                tf.constant(example["num_points"][None] > 0))
            grids[mode] = (to_dense(*grid) if mode == "sparse" else grid).numpy().astype(np.float32)
            scores[mode] = model({k: tf.constant(example[k][None]) for k in ("features", "coords", "num_points")}
                                 )[0].numpy().astype(np.float32)
    finally:
        keras.mixed_precision.set_dtype_policy("float32")
    dense, sparse = grids["dense"], grids["sparse"]
    assert dense.shape == sparse.shape == (1, 400, 352, 128)
    # bf16 keeps 8 significant bits: a few units in the last place of the largest value
    assert np.abs(sparse - dense).max() <= 2 ** -5 * np.abs(dense).max()
    assert np.mean(np.abs(sparse - dense)) < 1e-3 * np.abs(dense).mean() + 1e-3
    # the score logits after the RPN (its first block on stored columns in one, oneDNN's bf16
    # convolutions in the other: 20 layers of bf16 rounding in different orders)
    dense, sparse = scores["dense"], scores["sparse"]
    assert dense.shape == sparse.shape == (1, 200, 176, 2)
    assert np.abs(sparse - dense).max() <= 2 ** -4 * np.abs(dense).max()
    assert np.mean(np.abs(sparse - dense)) < 0.01 * np.abs(dense).mean()


def test_stored_columns_cover_every_cell_that_differs_from_the_background():
    """Brute force: after each middle layer, the dense output equals one background column
    everywhere outside that layer's stored columns (random voxels on a tiny grid, one in a corner)."""
    from voxelnet_keras.columns import layer_columns
    from voxelnet_keras.model import MiddleLayers
    rng = np.random.default_rng(3)
    grid = (10, 12, 14)
    flat = rng.choice(np.prod(grid), 6, replace=False)
    coords = np.stack(np.unravel_index(flat, grid), -1).astype(np.int32)
    coords[0] = (4, 0, 13)                                                   # a corner voxel
    coords, mask = tf.constant(coords[None]), tf.constant(np.ones((1, 6), bool))
    features = tf.constant(rng.normal(size=(1, 6, 8)), tf.float32)
    middle = MiddleLayers([4, 4, 4], grid, mode="dense")
    middle(features, coords, mask)
    dense = [middle.first(features, coords, mask)]
    for conv in middle.rest:
        dense.append(conv(dense[-1]))
    sets = layer_columns(coords, mask, grid[1:], 3)
    for i, (grid_out, columns) in enumerate(zip(dense, sets)):
        cells = np.transpose(grid_out.numpy()[0], (1, 2, 0, 3))              # (H, W, D, C)
        stored = np.zeros(grid[1:], bool)
        stored[columns.index.numpy()[:, 1], columns.index.numpy()[:, 2]] = True
        background = cells[~stored]
        assert len(background) > 0 and np.allclose(background, background[0], atol=1e-6), i
        assert int(columns.background_count) == (~stored).sum()
    # layer 0 stores the cells within one of a voxel only; the sets grow by one cell a layer
    sizes = [len(c.index) for c in sets]
    assert sizes[0] < sizes[1] < sizes[2] < np.prod(grid[1:])
    # each column's centre neighbour is its own row in the previous layer (or that layer's background)
    previous, columns = sets[1], sets[2]
    n_previous = len(previous.index)
    centre = columns.neighbours.numpy()[:, 4]
    own = previous.cell_map.numpy()[tuple(columns.index.numpy().T)]
    assert (centre == own).all() and (centre <= n_previous).all()
    corner = np.flatnonzero((columns.index.numpy()[:, 1:] == (0, 0)).all(1))[0]
    assert (columns.neighbours.numpy()[corner, [0, 1, 2, 3, 6]] == n_previous + 1).all()   # off the grid: zero


@pytest.mark.parametrize("training", [False, True])
def test_batchnorm_with_background_equals_batchnorm_of_the_whole_grid(training):
    """The sparse grid's BatchNorm (stored cells + a background row standing for `count` copies)
    against the plain one over the materialised grid: inference (the fused kernels) and training."""
    rng = np.random.default_rng(5)
    x = rng.normal(1.0, 2.0, size=(40, 3, 8)).astype(np.float32)
    background = rng.normal(-0.5, 0.3, size=(3, 8)).astype(np.float32)
    count = 700
    whole = np.concatenate([x, np.repeat(background[None], count, 0)]).astype(np.float64)   # (740, 3, 8)
    mean, var = whole.reshape(-1, 8).mean(0), whole.reshape(-1, 8).var(0)
    bn = BatchNorm(momentum=0.0)
    bn.build(x.shape)
    bn.gamma.assign(rng.uniform(0.5, 2, 8))
    bn.beta.assign(rng.normal(size=8))
    y, y_bg = bn(tf.constant(x), training=training, background=tf.constant(background), background_count=count)
    reference = (whole - mean) / np.sqrt(var + bn.epsilon) * bn.gamma.numpy() + bn.beta.numpy()
    np.testing.assert_allclose(y.numpy(), reference[:40], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(y_bg.numpy(), reference[40], rtol=1e-4, atol=1e-4)
    if training:                                         # the averages (momentum 0) take the whole grid's
        np.testing.assert_allclose(bn.moving_mean.numpy(), mean, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(bn.moving_var.numpy(), var, rtol=1e-4)


def test_rpn_heads_equal_the_1x1_convolutions_of_the_concatenated_maps():
    """The heads read the up-sampled maps one by one (the patch deconvolutions' before their
    depth_to_space): the same as concatenating the laid-out maps and applying the two Conv2D."""
    from voxelnet_keras.model import RPN
    rng = np.random.default_rng(4)
    rpn = RPN([[8, 2], [8, 2], [16, 2]], 8, 2)
    x = tf.constant(rng.normal(size=(2, 16, 24, 6)), tf.float32)
    score, regression = rpn(x, training=True)
    maps, y = [], x
    for block, up in zip(rpn.blocks, rpn.ups):
        for conv in block:
            y = conv(y, training=True)
        maps.append(up(y, training=True))
    joined = tf.concat(maps, -1)
    assert joined.shape == (2, 8, 12, 24)
    np.testing.assert_allclose(score.numpy(), rpn.score(joined).numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(regression.numpy(), rpn.regression(joined).numpy(), rtol=1e-5, atol=1e-5)


@pytest.mark.slow
def test_moving_averages_keep_a_box_independent_of_points_far_from_it(sample_root):
    """With each frame's own statistics, removing the voxels beyond x = 35 m changes the maps
    near the sensor (x < 10 m), out of every convolution's reach; with the moving averages
    (`inference.batchnorm: moving`, what frozen BatchNorm epochs train for) it changes nothing."""
    import keras
    from voxelnet_keras.model import build_model
    from voxelnet_keras.voxelize import voxelize
    config = load_config("small")
    voxels = voxelize(read_frame(kitti.Dataset(sample_root), "000001").points, config)
    near = voxels["coords"][:, 2] * config["voxel_size"]["x"] < 35
    assert (~near).sum() > 500
    near_columns = slice(0, 10 * 64 // 51)                           # x < 10 m on the 64-wide output map
    maps = {}
    for statistics in ("frame", "moving"):
        config["inference"]["batchnorm"] = statistics
        keras.utils.set_random_seed(0)
        model = build_model(config)
        for kept in (np.ones_like(near), near):
            score, regression = model({k: tf.constant(x[kept][None]) for k, x in voxels.items()}, training=False)
            maps.setdefault(statistics, []).append(np.concatenate([score, regression], -1)[0, :, near_columns])
    assert np.abs(maps["frame"][0] - maps["frame"][1]).max() > 1e-2
    np.testing.assert_allclose(maps["moving"][0], maps["moving"][1], atol=1e-6)


def test_the_heads_give_every_anchor_size_its_score_and_residuals(sample_root):
    """With anchor.extra_sizes the score map holds one channel per anchor (sizes x yaws) and the
    regression seven, in make_anchors' order: zero residuals decode to the anchors themselves."""
    import keras
    from voxelnet_keras.anchors import make_anchors
    from voxelnet_keras.model import build_model
    from voxelnet_keras.postprocess import detect
    from voxelnet_keras.voxelize import voxelize
    config = load_config("small")
    config["anchor"]["extra_sizes"] = [{"l": 10.1, "w": 2.6, "h": 3.3, "z": -0.1}]
    voxels = voxelize(read_frame(kitti.Dataset(sample_root), "000001").points, config)
    keras.utils.set_random_seed(0)
    score, regression = build_model(config)({k: tf.constant(x[None]) for k, x in voxels.items()}, training=False)
    anchors = make_anchors(config)
    assert score.shape == (1, 64, 64, 4) and regression.shape == (1, 64, 64, 28) and anchors.shape == (64, 64, 4, 7)
    logits = np.full((64, 64, 4), -9.0)
    logits[10, 20, 3] = 9.0                                           # only the truck-sized anchor at 90 degrees
    boxes, _ = detect(logits, np.zeros((64, 64, 28)), anchors, config, score_threshold=0.5)
    np.testing.assert_allclose(boxes, anchors[10, 20, 3][None], atol=1e-6)
