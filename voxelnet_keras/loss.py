"""VoxelNet's loss, paper eq. 1.8-1.10, with the sigmoid focal loss as a classification choice."""
from .backend import tf


def smooth_l1(x, threshold=1.0):
    """eq. 1.10: 0.5 x^2 where |x| < threshold, else |x| - 0.5 (for threshold 1)."""
    ax = tf.abs(x)
    return tf.where(ax < threshold, 0.5 * tf.square(ax) / threshold, ax - 0.5 * threshold)


def paper_classification(logits, pos, neg, c):
    """eq. 1.8's first two terms: alpha/N_pos sum BCE(p_pos, 1) + beta/N_neg sum BCE(p_neg, 0)."""
    n_pos, n_neg = tf.maximum(tf.reduce_sum(pos), 1.0), tf.maximum(tf.reduce_sum(neg), 1.0)
    bce_pos = tf.nn.sigmoid_cross_entropy_with_logits(tf.ones_like(logits), logits)
    bce_neg = tf.nn.sigmoid_cross_entropy_with_logits(tf.zeros_like(logits), logits)
    return c["alpha"] * tf.reduce_sum(bce_pos * pos) / n_pos + c["beta"] * tf.reduce_sum(bce_neg * neg) / n_neg


def focal_classification(logits, pos, neg, c):
    """Sigmoid focal loss (Lin et al. 2017, eq. 5), summed over positives and negatives and divided
    by N_pos: -alpha_t (1 - p_t)^gamma log p_t, with p_t = p and alpha_t = alpha on a positive,
    p_t = 1 - p and alpha_t = 1 - alpha on a negative."""
    p = tf.sigmoid(logits)
    p_t = pos * p + neg * (1.0 - p)
    alpha_t = pos * c["focal_alpha"] + neg * (1.0 - c["focal_alpha"])
    bce = tf.nn.sigmoid_cross_entropy_with_logits(pos, logits)       # -log p_t where pos or neg
    focal = alpha_t * tf.pow(1.0 - p_t, c["focal_gamma"]) * bce
    return tf.reduce_sum(focal * (pos + neg)) / tf.maximum(tf.reduce_sum(pos), 1.0)


CLASSIFICATION_LOSSES = {"eq_1_8": paper_classification, "focal": focal_classification}   # loss.classification


def voxelnet_loss(score_logits, regression, labels, residual_targets, config):
    """eq. 1.8: classification + 1/N_pos sum L_reg (eq. 1.9). Shapes: logits (B, H, W, A),
    regression (B, H, W, 7A), labels (B, N) in {1, 0, -1}, targets (B, N, 7). Returns (total, cls, reg)."""
    c = config["loss"]
    logits = tf.reshape(tf.cast(score_logits, tf.float32), [tf.shape(labels)[0], -1])
    reg = tf.reshape(tf.cast(regression, tf.float32), tf.shape(residual_targets))
    pos = tf.cast(labels == 1, tf.float32)
    neg = tf.cast(labels == 0, tf.float32)
    cls = CLASSIFICATION_LOSSES[c["classification"]](logits, pos, neg, c)
    l_reg = tf.reduce_sum(smooth_l1(residual_targets - reg, c["smooth_l1_threshold"]), -1)   # eq. 1.9
    reg_loss = tf.reduce_sum(l_reg * pos) / tf.maximum(tf.reduce_sum(pos), 1.0)
    return cls + reg_loss, cls, reg_loss
