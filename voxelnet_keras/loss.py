"""VoxelNet's loss, paper eq. 1.8-1.10."""
from .backend import tf


def smooth_l1(x, threshold=1.0):
    """eq. 1.10: 0.5 x^2 where |x| < threshold, else |x| - 0.5 (for threshold 1)."""
    ax = tf.abs(x)
    return tf.where(ax < threshold, 0.5 * tf.square(ax) / threshold, ax - 0.5 * threshold)


def voxelnet_loss(score_logits, regression, labels, residual_targets, config):
    """eq. 1.8: alpha/N_pos sum BCE(p_pos, 1) + beta/N_neg sum BCE(p_neg, 0)
    + 1/N_pos sum L_reg (eq. 1.9). Shapes: logits (B, H, W, A), regression (B, H, W, 7A),
    labels (B, N) in {1, 0, -1}, targets (B, N, 7). Returns (total, cls, reg)."""
    c = config["loss"]
    logits = tf.reshape(tf.cast(score_logits, tf.float32), [tf.shape(labels)[0], -1])
    reg = tf.reshape(tf.cast(regression, tf.float32), tf.shape(residual_targets))
    pos = tf.cast(labels == 1, tf.float32)
    neg = tf.cast(labels == 0, tf.float32)
    n_pos, n_neg = tf.maximum(tf.reduce_sum(pos), 1.0), tf.maximum(tf.reduce_sum(neg), 1.0)
    bce_pos = tf.nn.sigmoid_cross_entropy_with_logits(tf.ones_like(logits), logits)
    bce_neg = tf.nn.sigmoid_cross_entropy_with_logits(tf.zeros_like(logits), logits)
    cls = c["alpha"] * tf.reduce_sum(bce_pos * pos) / n_pos + c["beta"] * tf.reduce_sum(bce_neg * neg) / n_neg
    l_reg = tf.reduce_sum(smooth_l1(residual_targets - reg, c["smooth_l1_threshold"]), -1)   # eq. 1.9
    reg_loss = tf.reduce_sum(l_reg * pos) / n_pos
    return cls + reg_loss, cls, reg_loss
