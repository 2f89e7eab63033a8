"""Run folders: atomic writes of the weights and the history."""
import csv
import io
from pathlib import Path

from kitti.io import write_atomic, write_text_atomic


def save_weights_atomic(model, path):
    """Keras writes the .weights.h5 beside the target, then it is renamed into place."""
    write_atomic(path, lambda tmp: model.save_weights(str(tmp)))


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

