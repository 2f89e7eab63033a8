"""Writes the Colab notebooks of this folder from the cells below, and the README's Colab table for
them: `python notebooks/build_notebooks.py [--repo-url https://github.com/...]` (run it after editing
the cells). The repository's address comes from --repo-url, else from this clone's `origin` remote
where that is on GitHub; with neither, the notebooks ask for it and the README says how to open them."""
import argparse
import re
import subprocess
from pathlib import Path

import nbformat

HERE = Path(__file__).parent
README = HERE.parent / "README.md"
BRANCH = "main"
BADGES = re.compile(r"<!-- colab-badges -->.*?<!-- /colab-badges -->", re.S)
GITHUB = re.compile(r"^(?:https://github\.com/|git@github\.com:)([^/\s]+/[^/\s]+?)(?:\.git)?/?$")
NO_URL = ("Set REPO_URL at the top of this cell to the GitHub address of the repository this notebook came from, "
          "then run the cell again.")


def github_url(remote):
    """https://github.com/OWNER/NAME of a GitHub remote (https or ssh form), else None."""
    m = GITHUB.match(remote.strip())
    return f"https://github.com/{m.group(1)}" if m else None


def origin_url():
    """The GitHub address of this clone's `origin` remote, or None."""
    proc = subprocess.run(["git", "-C", str(HERE), "remote", "get-url", "origin"], capture_output=True, text=True)
    return github_url(proc.stdout) if proc.returncode == 0 else None


def built_url():
    """The address the built notebooks hold ("" where none was known when they were built)."""
    source = nbformat.read(HERE / "00_demo.ipynb", as_version=4).cells[1].source
    return re.search(r'^REPO_URL = "([^"]*)"', source, re.M).group(1)


def setup_cell(repo_url):
    return f'''# Colab set-up: clone (or update) at COMMIT, install what Colab lacks (never Colab's own TensorFlow and torch), mount Drive.
REPO_URL = "{repo_url}"  # @param {{type:"string"}}
COMMIT = "{BRANCH}"  # @param {{type:"string"}}
import os, subprocess, sys
IN_COLAB = "google.colab" in sys.modules
if IN_COLAB:
    if not REPO_URL:
        raise SystemExit("{NO_URL}")
    if os.environ.get("MOUNT_DRIVE", "1") == "1":
        from google.colab import drive
        drive.mount("/content/drive")
    CLONE = os.environ.get("COLAB_CLONE", "/content/repo")
    if not os.path.isdir(CLONE) and subprocess.run(["git", "clone", "-q", REPO_URL, CLONE]).returncode:
        raise SystemExit(f"git could not clone {{REPO_URL}}: set REPO_URL to your fork's address (public, or with a token).")
    # an existing clone (a rerun, or a VM kept from yesterday) moves to COMMIT too: a branch's newest, or one commit
    if subprocess.run(["git", "-C", CLONE, "fetch", "-q", "origin", COMMIT]).returncode or \\
            subprocess.run(["git", "-C", CLONE, "checkout", "-q", "--detach", "FETCH_HEAD"]).returncode:
        raise SystemExit(f"git could not fetch {{COMMIT!r}} from {{REPO_URL}}: set COMMIT to a branch or commit of it.")
    print("code at", subprocess.run(["git", "-C", CLONE, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip())
    os.chdir(CLONE)
else:
    os.chdir(os.environ.get("REPO_ROOT", os.path.abspath("..")))
sys.path.insert(0, os.getcwd())
from notebooks import colab
if IN_COLAB:
    colab.install()       # requirements.txt's pins for what is missing; a table of the versions found
print("working in", os.getcwd())'''


def params_cell(needs_kitti):
    """The parameters; a notebook that reads KITTI copies it from Drive to the VM's disk under Colab."""
    kitti = '''
elif IN_COLAB:   # read every epoch: from the VM's disk, copied (or unzipped) from Drive once per VM
    try:
        DATA_ROOT = str(colab.local_copy(KITTI_ON_DRIVE, os.environ.get("COLAB_LOCAL_KITTI", "/content/kitti")))
    except FileNotFoundError as missing:
        raise SystemExit(str(missing))''' if needs_kitti else ""
    return f'''# Parameters. SMOKE=1 runs every step on synthetic data with tiny epochs (the test suite does).
import os
SMOKE = os.environ.get("SMOKE") == "1"
DRIVE = "/content/drive/MyDrive/fusion" if IN_COLAB else "runs_nb"
WORK = os.environ.get("NOTEBOOK_WORK", DRIVE)          # runs live here: on Drive they survive a disconnect
KITTI_ON_DRIVE = os.environ.get("KITTI_ROOT", "/content/drive/MyDrive/kitti")
if SMOKE:
    DATA_ROOT = os.path.join(WORK, "synth"){kitti}
else:
    DATA_ROOT = KITTI_ON_DRIVE
SPLIT_TRAIN, SPLIT_VAL = ("train", "val")
os.makedirs(WORK, exist_ok=True)
sh = lambda *args: colab.run(args)      # a step: output streams here; a failure stops with its last lines'''


GPU = '''# Training wants a GPU runtime; set RUN_ON_CPU to go on without one (hours per epoch).
RUN_ON_CPU = False  # @param {type:"boolean"}
colab.check_gpu(run_on_cpu=RUN_ON_CPU or SMOKE)'''

def notebooks(repo_url):
    """Each notebook's cells: its markdown title, then its code cells."""
    setup = setup_cell(repo_url)
    return {
    "00_demo.ipynb": [
        "# 0. The demo\nNo KITTI and no weights: `fusion.py --demo` writes synthetic KITTI, trains a small VoxelNet and a ResNet-18 on it (the first time 5-35 minutes on the 2-core CPUs measured, by their kind: docs/performance.md; a GPU runtime is not needed), caches them on Drive and fuses frame 000123. Later runs take seconds.",
        setup, params_cell(needs_kitti=False),
        '''CACHE = os.path.join(WORK, "demo")     # on Drive: the trained demo survives the VM
if SMOKE:   # the smoke test's own small runs (notebooks 01-03) stand in for the demo's 15-minute training
    import json, kitti
    from tools import demo
    frame = kitti.Dataset(DATA_ROOT).ids(SPLIT_VAL)[0]
    os.makedirs(CACHE, exist_ok=True)
    json.dump({"data_root": DATA_ROOT, "voxelnet": os.path.join(WORK, "voxelnet", "voxelnet.weights.h5"),
               "classifier": os.path.join(WORK, "classifier", "classifier.pth"), "version": demo.DEMO_VERSION},
              open(os.path.join(CACHE, "ready.json"), "w"))
else:
    frame = "000123"
sh("fusion.py", "--demo", "--demo-cache", CACHE, "--frame", frame, "--out", os.path.join(WORK, "demo_out"),
   *(["--score-threshold", 0.05] if SMOKE else []))''',
        '''from IPython.display import Image, display
display(Image(os.path.join(WORK, "demo_out", f"{frame}.png")))
display(Image(os.path.join(WORK, "demo_out", f"{frame}_bev.png")))''',
    ],
    "01_prepare_data.ipynb": [
        "# 1. Prepare the data\nKITTI from Google Drive (or synthetic KITTI in smoke mode), a FOV check, the crops and class counts.",
        setup, params_cell(needs_kitti=True),
        '''if SMOKE and not os.path.isdir(os.path.join(DATA_ROOT, "training")):
    sh("-m", "kitti.synth", "--out", DATA_ROOT, "--frames", 8, "--seed", 0)''',
        '''import kitti
from kitti.frame import read_frame
data = kitti.Dataset(DATA_ROOT)
frame = data.ids(SPLIT_TRAIN)[0]
cloud, seen = data.velodyne(frame), read_frame(data, frame).points
print(f"frame {frame}: {len(cloud)} points, {len(seen) / len(cloud):.1%} in the camera's view (the paper keeps only those)")''',
        '''sh("-m", "resnet_fastai.crops", "--data-root", DATA_ROOT, "--split", SPLIT_TRAIN, "--out", os.path.join(WORK, "crops"),
   "--per-class", 1000)
from IPython.display import Image, display
display(Image(os.path.join(WORK, "crops", "class_counts.png")))''',
    ],
    "02_train_voxelnet.ipynb": [
        "# 2. Train VoxelNet\nThe paper's schedule (SGD 0.01 for 30 epochs, 0.001 for 5, effective batch 16), in micro-batches of one frame: BatchNorm statistics and eq. 1.8's N_pos, N_neg are then per frame, as at inference. One frame at the paper grid fits every Colab GPU; if yours still runs out of memory, use `--precision fp16` (or bf16) rather than a smaller batch. Each epoch validates on 200 fixed val frames, the last one on all 3,769. Rerun the cell after a disconnect: it resumes.",
        setup, params_cell(needs_kitti=True), GPU,
        '''config, epochs = ("small", 1) if SMOKE else ("paper", 35)     # precision auto: bf16 or fp16 by GPU
sh("-m", "voxelnet_keras.train", "--config", config, "--data-root", DATA_ROOT, "--split", SPLIT_TRAIN,
   "--val-split", SPLIT_VAL, "--val-frames", 2 if SMOKE else 200, "--out", os.path.join(WORK, "voxelnet"),
   "--epochs", epochs, *(["--batch-size", 2] if SMOKE else []))   # default: 16 micro-batches of one frame''',
        '''from IPython.display import Image, display
display(Image(os.path.join(WORK, "voxelnet", "loss.png")))''',
    ],
    "03_train_classifier.ipynb": [
        "# 3. Train the classifier\n`Resize(460)`, `aug_transforms(size=224)`, `lr_find`, `fit_one_cycle(60, 3e-3)` frozen, then `unfreeze` and `fit_one_cycle(100, slice(1e-6, 1e-5))`. Resumes after a disconnect.",
        setup, params_cell(needs_kitti=True), GPU,
        '''args = (["--arch", "resnet18", "--no-pretrained", "--stage1-epochs", 1, "--stage2-epochs", 1, "--batch-size", 8,
         "--presize", 48, "--size", 32, "--lr-find-iters", 5, "--workers", 0] if SMOKE else [])
sh("-m", "resnet_fastai.train", "--crops", os.path.join(WORK, "crops"), "--out", os.path.join(WORK, "classifier"), *args)''',
        '''import json
print(json.dumps(json.load(open(os.path.join(WORK, "classifier", "metrics.json")))["stage2"], indent=1)[:800])''',
    ],
    "04_fuse.ipynb": [
        "# 4. Fuse and look at frames",
        setup, params_cell(needs_kitti=True),
        '''import kitti
colab.need_runs(WORK, "voxelnet", "classifier")
frame = kitti.Dataset(DATA_ROOT).ids(SPLIT_VAL)[0]
sh("fusion.py", "--frame", frame, "--data-root", DATA_ROOT, "--voxelnet-weights",
   os.path.join(WORK, "voxelnet", "voxelnet.weights.h5"), "--classifier-weights", os.path.join(WORK, "classifier"),
   "--out", os.path.join(WORK, "fused"), *(["--score-threshold", 0.05] if SMOKE else []))
from IPython.display import Image, display
display(Image(os.path.join(WORK, "fused", f"{frame}.png")))
display(Image(os.path.join(WORK, "fused", f"{frame}_bev.png")))''',
    ],
    "05_paper_tables.ipynb": [
        "# 5. Reproduce the paper's tables",
        setup, params_cell(needs_kitti=True),
        '''colab.need_runs(WORK, "voxelnet", "classifier")
sh("paper_tables.py", "--voxelnet-run", os.path.join(WORK, "voxelnet"), "--classifier-run", os.path.join(WORK, "classifier"),
   "--data-root", DATA_ROOT, "--split", SPLIT_VAL, "--out", os.path.join(WORK, "tables"))
from IPython.display import Markdown, display
display(Markdown(open(os.path.join(WORK, "tables", "tables.md")).read()))''',
    ],
}


def readme_badges(repo_url):
    """The README's table of the notebooks: with a known repository address a badge opening each in Colab,
    else one line saying how to open them."""
    rows = ["<!-- colab-badges -->", "| step | notebook |", "| --- | --- |"]
    repo = repo_url.removeprefix("https://github.com/")
    for name, cells in notebooks(repo_url).items():
        title = cells[0].splitlines()[0].lstrip("# ")
        url = f"https://colab.research.google.com/github/{repo}/blob/{BRANCH}/notebooks/{name}"
        badge = f"[![Open In Colab](https://colab.research.google.com/assets/colab-badge.svg)]({url}) " if repo_url else ""
        rows.append(f"| {title} | {badge}[`{name}`](notebooks/{name}) |")
    if not repo_url:
        rows += ["", "To open one in Colab: *File > Open notebook > GitHub*, your copy's GitHub address, then the "
                     "notebook; `python notebooks/build_notebooks.py --repo-url` with that address writes a badge "
                     "here for each."]
    return "\n".join(rows + ["<!-- /colab-badges -->"])


def build(repo_url):
    text = README.read_text()
    if not BADGES.search(text):
        raise SystemExit(f"{README} has no <!-- colab-badges --> block to fill")
    README.write_text(BADGES.sub(lambda _: readme_badges(repo_url), text))
    for name, cells in notebooks(repo_url).items():
        nb = nbformat.v4.new_notebook()
        nb.cells = [nbformat.v4.new_markdown_cell(cells[0])] + [nbformat.v4.new_code_cell(c) for c in cells[1:]]
        for i, cell in enumerate(nb.cells):
            cell.id = f"cell-{i}"                           # stable ids: a rebuild changes only what changed
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
        nb.metadata["colab"] = {"provenance": []}
        nbformat.write(nb, HERE / name)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python notebooks/build_notebooks.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--repo-url", help="the repository's GitHub address (default: this clone's origin remote, if on GitHub)")
    args = p.parse_args(argv)
    url = args.repo_url if args.repo_url is not None else origin_url()
    if url and not github_url(url):
        p.error(f"--repo-url {url}: not a GitHub address (https://github.com/OWNER/NAME)")
    build(github_url(url) if url else "")
    print(f"notebooks and the README's Colab table written for {url or 'no known repository address'}")


if __name__ == "__main__":
    main()
