"""Figures of a VoxelNet run (the paper's Fig. 3.1)."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from kitti.io import save_figure_atomic
from .history import LOSSES


def _series(history, key):
    """(epochs, values) of the rows that hold `key` (validation may run every few epochs)."""
    rows = [r for r in history if r.get(key) not in (None, "")]
    return [int(r["epoch"]) for r in rows], [float(r[key]) for r in rows]


def plot_history(history, path):
    """Fig. 3.1 (training and validation loss) and the validation split's moderate BEV AP."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.5))
    for ax, prefix, title in ((axes[0], "", "training"), (axes[1], "val_", "validation")):
        for key in LOSSES:
            epochs, values = _series(history, prefix + key)
            if values:
                ax.plot(epochs, values, marker="." if prefix else None, label=key)
        ax.set_title(f"VoxelNet {title} loss")
        ax.set_xlabel("epoch")
        if ax.lines:
            ax.legend()
    epochs, values = _series(history, "val_bev_ap")
    axes[2].plot(epochs, values, marker=".")
    axes[2].set_title("validation: moderate BEV AP (R11, paper protocol)")
    axes[2].set_xlabel("epoch")
    axes[2].set_ylim(0, 100)
    save_figure_atomic(fig, path, dpi=110, bbox_inches="tight")
    plt.close(fig)
