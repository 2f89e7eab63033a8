"""The classifier's figures: lr_find, losses, one-cycle schedules, confusion matrix (Figs. 3.2-3.8)."""
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from kitti.io import save_figure_atomic


def save_figure(fig, path):
    save_figure_atomic(fig, path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def save_current_figure(path, title):
    fig = plt.gcf()
    fig.suptitle(title)
    save_figure(fig, path)


def plot_history(history, path, stage):
    fig, ax = plt.subplots(figsize=(6, 3.5))
    epochs = [r["epoch"] for r in history]
    for key in ("train_loss", "valid_loss"):
        ax.plot(epochs, [r[key] for r in history], label=key)
    ax.set_xlabel("epoch"), ax.set_ylabel("loss"), ax.legend(), ax.set_title(f"ResNet {stage} losses")
    save_figure(fig, path)


def plot_schedule(schedule, path, stage):
    fig, axes = plt.subplots(1, 2, figsize=(9, 3))
    it = [r["iteration"] for r in schedule]
    axes[0].plot(it, [r["lr"] for r in schedule]), axes[0].set_title("learning rate")
    axes[1].plot(it, [r["mom"] for r in schedule]), axes[1].set_title("momentum")
    for ax in axes:
        ax.set_xlabel("iteration")
    fig.suptitle(f"one-cycle schedule, {stage}")
    save_figure(fig, path)


def plot_confusion(cm, classes, path):
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.imshow(cm, cmap="Blues")
    ax.set_xticks(range(len(classes)), classes, rotation=45), ax.set_yticks(range(len(classes)), classes)
    for i in range(len(classes)):
        for j in range(len(classes)):
            ax.text(j, i, int(cm[i, j]), ha="center", va="center", color="black")
    ax.set_xlabel("predicted"), ax.set_ylabel("actual"), ax.set_title("Confusion matrix (paper Fig. 3.8)")
    save_figure(fig, path)
