"""Figures of a VoxelNet run (the paper's Fig. 3.1)."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from .runio import save_figure_atomic


def plot_history(history, path):
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    epochs = [int(r["epoch"]) for r in history]
    for ax, prefix, title in ((axes[0], "", "training"), (axes[1], "val_", "validation")):
        for key in ("loss", "cls_loss", "reg_loss"):
            values = [float(r[prefix + key]) if r.get(prefix + key) not in (None, "") else None for r in history]
            if any(v is not None for v in values):
                ax.plot(epochs, values, label=key)
        ax.set_title(f"VoxelNet {title} loss")
        ax.set_xlabel("epoch")
        if ax.lines:
            ax.legend()
    save_figure_atomic(fig, path)
    plt.close(fig)
