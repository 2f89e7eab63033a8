"""The paper's classification metrics (Tables 3.2-3.4) from a confusion matrix."""
import numpy as np


def confusion_matrix(targets, predictions, n_classes):
    """rows: true class, columns: predicted class."""
    cm = np.zeros((n_classes, n_classes), dtype=np.int64)
    np.add.at(cm, (np.asarray(targets), np.asarray(predictions)), 1)
    return cm


def classification_metrics(cm, classes):
    """accuracy; macro precision, recall, F1; per-class accuracy = correct / total of the class."""
    cm = np.asarray(cm, dtype=np.float64)
    tp = np.diag(cm)
    with np.errstate(invalid="ignore", divide="ignore"):
        precision = np.where(cm.sum(0) > 0, tp / cm.sum(0), 0.0)
        recall = np.where(cm.sum(1) > 0, tp / cm.sum(1), 0.0)
        f1 = np.where(precision + recall > 0, 2 * precision * recall / (precision + recall), 0.0)
    return {"accuracy": float(tp.sum() / max(cm.sum(), 1)), "precision": float(precision.mean()),
            "recall": float(recall.mean()), "f1": float(f1.mean()),
            "per_class_accuracy": {c: float(r) for c, r in zip(classes, recall)}}
