"""What the notebooks' set-up and step cells run on Colab (and anywhere else): the pinned
installs of what the VM lacks, a table of the versions found, steps whose output streams into
the cell, and the one-time copy of KITTI to the VM's local disk."""
import os
import re
import shutil
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# Colab's own builds, matched to its CUDA: compared with requirements.txt, never replaced.
NEVER_REPLACED = ("tensorflow", "keras", "torch", "torchvision")
PIN = re.compile(r"^\s*([A-Za-z0-9_.\-]+)\s*(==|>=)\s*([^\s#;]+)")


def requirements(path=REPO / "requirements.txt"):
    """[(name, operator, version)] of requirements.txt's pinned and floored lines."""
    found = []
    for line in Path(path).read_text().splitlines():
        m = PIN.match(line)
        if m:
            found.append((m.group(1).lower(), m.group(2), m.group(3)))
    return found


def installed_version(name):
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def _satisfied(version, op, wanted):
    if version is None:
        return False
    if op == "==":
        return version == wanted
    as_tuple = lambda v: tuple(int(x) for x in re.findall(r"\d+", v)[:3])
    return as_tuple(version) >= as_tuple(wanted)


def install_plan(reqs, version_of=installed_version):
    """(pip install arguments, constraints lines): the requirements this machine lacks or holds
    in another version, except Colab's frameworks, which are pinned as found (so pip cannot
    replace them while resolving fastai and the rest)."""
    to_install, constraints = [], []
    for name, op, wanted in reqs:
        version = version_of(name)
        if name in NEVER_REPLACED:
            if version is not None:
                constraints.append(f"{name}=={version}")
        elif not _satisfied(version, op, wanted):
            to_install.append(f"{name}{op}{wanted}")
    return to_install, constraints


def version_table(reqs, version_of=installed_version):
    """Markdown-ish table of each requirement and the version found, with a warning mark where
    they differ (the frameworks are Colab's: a difference there is expected, and named)."""
    rows = ["package         wanted        found"]
    for name, op, wanted in reqs:
        version = version_of(name) or "missing"
        mark = "" if _satisfied(version_of(name), op, wanted) else "   <- differs from requirements.txt"
        rows.append(f"{name:15} {op}{wanted:11} {version}{mark}")
    return "\n".join(rows)


def install(reqs=None):
    """pip install what is missing, under constraints that keep the frameworks found; prints the
    table. COLAB_PIP names another pip program (the tests' recorder)."""
    reqs = requirements() if reqs is None else reqs
    pip = [os.environ["COLAB_PIP"]] if os.environ.get("COLAB_PIP") else [sys.executable, "-m", "pip"]
    packages, constraints = install_plan(reqs)
    if packages:
        constraint_file = Path(os.environ.get("TMPDIR", "/tmp")) / "colab-constraints.txt"
        constraint_file.write_text("".join(f"{c}\n" for c in constraints))
        run([*pip, "install", "-q", *packages, "-c", str(constraint_file)], python=False)
    print(version_table(reqs))
    return packages, constraints


class StepFailed(RuntimeError):
    pass


def run(args, python=True, tail_lines=30):
    """Run a step (`python -u ARGS`, or a plain command) with its output streamed into the cell as
    it comes (Colab shows nothing of a child that writes to the kernel's own stdout); a failure
    raises StepFailed with the step's last lines."""
    command = [sys.executable, "-u", *map(str, args)] if python else list(map(str, args))
    print("$", " ".join(command[2:] if python else command), flush=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)
    tail = b""
    while True:
        chunk = os.read(proc.stdout.fileno(), 4096)
        if not chunk:
            break
        sys.stdout.write(chunk.decode("utf-8", "replace"))
        sys.stdout.flush()
        tail = (tail + chunk)[-20000:]
    code = proc.wait()
    if code:
        last = "\n".join(tail.decode("utf-8", "replace").splitlines()[-tail_lines:])
        raise StepFailed(f"step failed (exit {code}): {' '.join(command)}\n{last}")


def local_copy(source, target):
    """KITTI on the VM's disk, made once per VM: a folder in the KITTI layout is copied, a folder
    of the official zips (data_object_velodyne.zip, ...) is unzipped. Returns the local root."""
    source, target = Path(source), Path(target)
    stamp = target / ".copied"
    if stamp.is_file():
        return target
    zips = sorted(source.glob("data_object_*.zip"))
    target.mkdir(parents=True, exist_ok=True)
    if zips:
        for z in zips:
            print(f"unzipping {z.name} to {target}", flush=True)
            with zipfile.ZipFile(z) as f:
                f.extractall(target)
        if (source / "ImageSets").is_dir():
            shutil.copytree(source / "ImageSets", target / "ImageSets", dirs_exist_ok=True)
    else:
        if not (source / "training").is_dir():
            raise FileNotFoundError(
                f"No KITTI at {source}: put KITTI's object zips there (data_object_velodyne.zip, "
                "data_object_image_2.zip, data_object_calib.zip, data_object_label_2.zip: 41 GB, more than Drive's "
                "free 15 GB; docs/colab.md says what fits) or their unzipped training/ folder, or set KITTI_ROOT "
                "to the folder that holds them.")
        print(f"copying {source} to {target} (once per VM)", flush=True)
        shutil.copytree(source, target, dirs_exist_ok=True)
    stamp.touch()
    return target


RUNS = {"voxelnet": ("voxelnet.weights.h5", "02_train_voxelnet"), "classifier": ("classifier.pth", "03_train_classifier")}


def need_runs(work, *names):
    """Stop with one sentence where a notebook needs a run (voxelnet, classifier) that is not in `work` yet."""
    missing = [(name, *RUNS[name]) for name in names if not (Path(work) / name / RUNS[name][0]).is_file()]
    if missing:
        raise SystemExit("No trained " + " and no ".join(f"{n} ({Path(work) / n / f})" for n, f, _ in missing)
                         + ": run notebook " + " and ".join(nb for *_, nb in missing) + " first.")


NO_GPU = ("This runtime has no GPU: choose Runtime > Change runtime type > GPU (T4 or better) and run the "
          "notebook again, or set RUN_ON_CPU = True to train on the CPU anyway (hours per epoch).")


def gpu_names():
    """The GPUs `nvidia-smi -L` lists (none where it is missing or fails)."""
    if not shutil.which("nvidia-smi"):
        return []
    proc = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True)
    return [line for line in proc.stdout.splitlines() if line.startswith("GPU ")] if proc.returncode == 0 else []


def check_gpu(run_on_cpu=False, gpus=None):
    """A training notebook's first check: the GPU it will use, or the sentence saying how to get
    one; without one it stops unless `run_on_cpu`."""
    gpus = gpu_names() if gpus is None else gpus
    if gpus:
        print(f"GPU: {gpus[0]}")
    elif run_on_cpu:
        print("No GPU; RUN_ON_CPU is set: training on the CPU.")
    else:
        raise SystemExit(NO_GPU)
    return bool(gpus)
