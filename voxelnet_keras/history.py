"""A VoxelNet run's history.csv, one row an epoch: its columns, each named here once (the epoch's
training sums, validation's figures, the rate), and the ones TensorBoard shows."""

LOSSES = ("loss", "cls_loss", "reg_loss")      # eq. 1.8 plus the regression term; its two parts
SCORES = ("pos_score", "neg_above")            # positives' mean score; negatives' share above the threshold
VALIDATION = (*(f"val_{c}" for c in (*LOSSES, *SCORES)), "val_boxes_per_frame", "val_bev_ap")
COLUMNS = ("epoch", "steps", *LOSSES, *SCORES, *VALIDATION, "lr", "grad_norm", "seconds")
TENSORBOARD = {*LOSSES, *SCORES, "val_loss", "val_boxes_per_frame", "val_bev_ap", "grad_norm"}
