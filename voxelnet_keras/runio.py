"""Run folders: atomic writes of weights, history and figures."""
import csv
import io
import os
from pathlib import Path

from kitti.io import write_text_atomic


def save_weights_atomic(model, path):
    """Keras writes the .weights.h5 beside the target, then it is renamed into place."""
    path = Path(path)
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    model.save_weights(tmp)
    os.replace(tmp, path)


def write_csv_atomic(path, rows, fields):
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fields)
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(path, buffer.getvalue())


def read_csv(path):
    path = Path(path)
    if not path.is_file():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def save_figure_atomic(fig, path):
    path = Path(path)
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    fig.savefig(tmp, format=path.suffix[1:], dpi=110, bbox_inches="tight")
    os.replace(tmp, path)
