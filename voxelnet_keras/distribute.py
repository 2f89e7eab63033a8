"""--strategy default|mirrored|multiworker -> a tf.distribute strategy, and who writes the run.

mirrored: MirroredStrategy over this machine's GPUs (or, without GPUs, over the logical CPU
devices that train --cpu-replicas asks backend.use_cpu_devices for: a check of the wiring, no faster).
multiworker: MultiWorkerMirroredStrategy across the machines that TF_CONFIG lists. The training
loop is the same for all three (train.py)."""
import json
import os

STRATEGIES = ("default", "mirrored", "multiworker")


def check_strategy(name):
    """What the strategy needs of this process's environment, said before TensorFlow loads."""
    if name not in STRATEGIES:
        raise ValueError(f"--strategy is one of {', '.join(STRATEGIES)}, not {name!r}")
    if name == "multiworker" and "TF_CONFIG" not in os.environ:
        raise ValueError("--strategy multiworker needs TF_CONFIG (the cluster and this worker's task); "
                         "see docs/kitti.md, 'More than one GPU'")


def make_strategy(name):
    from .backend import tf
    check_strategy(name)
    if name == "multiworker":
        return tf.distribute.MultiWorkerMirroredStrategy()
    if name == "default":
        return tf.distribute.get_strategy()
    cpus = tf.config.list_logical_devices("CPU")
    if not tf.config.list_logical_devices("GPU") and len(cpus) > 1:     # logical CPUs (--cpu-replicas)
        return tf.distribute.MirroredStrategy([d.name for d in cpus])
    return tf.distribute.MirroredStrategy()


def worker(strategy):
    """(this worker's index, number of workers) from TF_CONFIG; a chief task, if listed, is 0.
    One machine is worker 0 of 1."""
    from .backend import tf
    if not isinstance(strategy, tf.distribute.MultiWorkerMirroredStrategy):
        return 0, 1
    config = json.loads(os.environ["TF_CONFIG"])
    cluster, task = config["cluster"], config["task"]
    chiefs = len(cluster.get("chief", []))
    index = 0 if task["type"] == "chief" else chiefs + int(task["index"])
    return index, chiefs + len(cluster.get("worker", []))


def is_chief(strategy):
    """Worker 0 writes the run folder (weights, history, figures); the others only train."""
    return worker(strategy)[0] == 0
