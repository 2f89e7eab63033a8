"""The notebooks' Colab set-up cell, executed as Colab would run it on a fake `google.colab`
module (no network: pip is a recording script, the repository a local clone), and the step
runner that streams a child's output into the cell."""
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
from notebooks import build_notebooks, colab  # noqa: E402

# Installed before the cell runs: google.colab (drive.mount records its call), and a metadata
# view of a Colab VM (its own torch build, no fastai) so the plan is what Colab would get.
FAKE_COLAB = textwrap.dedent('''
    import sys, types, json, os
    from importlib import metadata
    google, colab_mod, drive = types.ModuleType("google"), types.ModuleType("google.colab"), types.ModuleType("drive")
    drive.mount = lambda path: print("mounted", path)
    colab_mod.drive = drive
    google.colab = colab_mod
    sys.modules.update({"google": google, "google.colab": colab_mod, "google.colab.drive": drive})
    vm = json.loads(os.environ["FAKE_VM"])
    real = metadata.version
    def version(name):
        if name in vm:
            if vm[name] is None:
                raise metadata.PackageNotFoundError(name)
            return vm[name]
        return real(name)
    metadata.version = version
''')
VM = {"torch": "2.9.0+cu126", "tensorflow": "2.19.0", "fastai": None, "opencv-python-headless": None}


def setup_cell(repo_url):
    return build_notebooks.setup_cell(repo_url)


def run_cell(source, tmp_path):
    pip_log = tmp_path / "pip.json"
    pip = tmp_path / "pip"
    pip.write_text(f"#!{sys.executable}\nimport json, sys\njson.dump(sys.argv[1:], open({str(pip_log)!r}, 'w'))\n"
                   "print('pip ran')\n")
    pip.chmod(0o755)
    env = dict(os.environ, FAKE_VM=json.dumps(VM), COLAB_CLONE=str(tmp_path / "clone"), COLAB_PIP=str(pip),
               MOUNT_DRIVE="1", TMPDIR=str(tmp_path))
    proc = subprocess.run([sys.executable, "-c", FAKE_COLAB + source], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)
    return proc, (json.loads(pip_log.read_text()) if pip_log.is_file() else None)


def test_no_repository_address_stops_with_one_sentence(tmp_path):
    proc, pip_args = run_cell(setup_cell(""), tmp_path)
    assert proc.returncode == 1 and pip_args is None
    assert proc.stderr.strip() == build_notebooks.NO_URL


def test_set_repository_clones_from_a_local_path_and_installs_only_the_pins_colab_lacks(tmp_path):
    proc, pip_args = run_cell(setup_cell(str(REPO)), tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (tmp_path / "clone" / "notebooks" / "colab.py").is_file() and "mounted /content/drive" in proc.stdout
    reqs = colab.requirements()
    pins = dict((n, op + v) for n, op, v in reqs)
    assert pip_args[:2] == ["install", "-q"] and pip_args[-2] == "-c"
    assert sorted(pip_args[2:-2]) == [f"fastai{pins['fastai']}", f"opencv-python-headless{pins['opencv-python-headless']}"]
    constraints = Path(pip_args[-1]).read_text().split()
    assert "torch==2.9.0+cu126" in constraints and "tensorflow==2.19.0" in constraints   # kept, never replaced
    assert "torch" in proc.stdout and "2.9.0+cu126   <- differs from requirements.txt" in proc.stdout


def test_install_plan_never_replaces_the_frameworks():
    reqs = [("torch", "==", "2.14.1"), ("tensorflow", "==", "2.22.0"), ("fastai", "==", "2.8.12"),
            ("numpy", ">=", "2.0"), ("matplotlib", ">=", "3.8")]
    found = {"torch": "2.9.0", "tensorflow": "2.19.0", "fastai": "2.7.19", "numpy": "2.0.2", "matplotlib": None}
    packages, constraints = colab.install_plan(reqs, found.get)
    assert packages == ["fastai==2.8.12", "matplotlib>=3.8"]
    assert constraints == ["torch==2.9.0", "tensorflow==2.19.0"]


def test_step_output_streams_line_by_line(capfd):
    child = "import time\nprint('first', flush=False)\ntime.sleep(1.5)\nprint('second')\n"
    seen = []

    class Recorder:
        def write(self, text):
            seen.append((time.perf_counter(), text))

        def flush(self):
            pass

    saved, sys.stdout = sys.stdout, Recorder()
    try:
        start = time.perf_counter()
        colab.run(["-c", child])
        end = time.perf_counter()
    finally:
        sys.stdout = saved
    first = next(t for t, text in seen if "first" in text)
    assert first - start < end - start - 1.0       # 'first' came a second before the step ended
    assert any("second" in text for _, text in seen)


def test_failed_step_stops_with_its_last_lines():
    with pytest.raises(colab.StepFailed, match=r"exit 3[\s\S]*the last words"):
        colab.run(["-c", "import sys; print('the last words'); sys.exit(3)"])


def test_local_copy_happens_once(tmp_path):
    src = tmp_path / "drive" / "kitti"
    (src / "training" / "calib").mkdir(parents=True)
    (src / "training" / "calib" / "000000.txt").write_text("x")
    target = colab.local_copy(src, tmp_path / "local")
    assert (target / "training" / "calib" / "000000.txt").read_text() == "x"
    (src / "training" / "calib" / "000001.txt").write_text("y")
    colab.local_copy(src, tmp_path / "local")                     # stamped: not copied again
    assert not (target / "training" / "calib" / "000001.txt").exists()
    with pytest.raises(FileNotFoundError, match="No KITTI at .*data_object_velodyne.zip"):
        colab.local_copy(tmp_path / "empty", tmp_path / "other")


def test_an_existing_clone_moves_to_the_commit_asked_for(tmp_path):
    """A rerun (or a VM kept from an earlier day) finds the clone there: the cell brings it to COMMIT."""
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    older = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD~1"], capture_output=True, text=True).stdout.strip()
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
    subprocess.run(["git", "-C", str(clone), "checkout", "-q", older], check=True)
    cell = setup_cell(str(REPO)).replace(f'COMMIT = "{build_notebooks.BRANCH}"', f'COMMIT = "{head}"')
    proc, _ = run_cell(cell, tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    moved = subprocess.run(["git", "-C", str(clone), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    assert moved == head and f"code at {head[:7]}" in proc.stdout
    proc, _ = run_cell(cell.replace(f'COMMIT = "{head}"', 'COMMIT = "no-such-branch"'), tmp_path)
    assert proc.returncode == 1 and "could not fetch 'no-such-branch'" in proc.stderr


def test_a_training_notebook_without_a_gpu_says_how_to_get_one(capsys):
    with pytest.raises(SystemExit) as stop:
        colab.check_gpu(run_on_cpu=False, gpus=[])
    assert str(stop.value) == colab.NO_GPU and "Runtime > Change runtime type > GPU" in colab.NO_GPU
    assert colab.check_gpu(run_on_cpu=True, gpus=[]) is False          # the user insists: it goes on
    assert colab.check_gpu(gpus=["GPU 0: Tesla T4 (UUID: GPU-1)"]) is True
    assert "GPU: GPU 0: Tesla T4" in capsys.readouterr().out


def notebook_code(name):
    import nbformat
    return [c.source for c in nbformat.read(REPO / "notebooks" / name, as_version=4).cells if c.cell_type == "code"]


@pytest.fixture(scope="module")
def colab_vm(tmp_path_factory):
    """A simulated Colab VM shared by the notebooks: one clone of this repository (the set-up cell moves it to
    main), a Drive folder, the VM's local disk."""
    return tmp_path_factory.mktemp("colab_vm")


def run_notebook(name, vm, kitti_on_drive=None, steps_recorded=False):
    """The notebook's code cells in order under the simulated Colab, as one process; `steps_recorded`
    replaces its step runner by a line per step (the demo's first run trains for minutes)."""
    cells = notebook_code(name)      # the user fills in the form field: here, this repository as a local path
    cells[0] = re.sub(r'^REPO_URL = "[^"]*"', f'REPO_URL = "{REPO}"', cells[0], flags=re.M)
    if steps_recorded:
        cells = cells[:2] + ['sh = lambda *args: print("STEP", *map(str, args))'] + cells[2:]
    drive = vm / "drive"
    kitti_root = drive / "kitti"
    if kitti_on_drive is not None and not kitti_root.exists():
        shutil.copytree(kitti_on_drive, kitti_root)
    pip_log, pip = vm / "pip.json", vm / "pip"
    pip.write_text(f"#!{sys.executable}\nimport json, sys\njson.dump(sys.argv[1:], open({str(pip_log)!r}, 'w'))\n")
    pip.chmod(0o755)
    env = dict(os.environ, FAKE_VM=json.dumps(VM), COLAB_CLONE=str(vm / "clone"), COLAB_PIP=str(pip), MOUNT_DRIVE="1",
               TMPDIR=str(vm), NOTEBOOK_WORK=str(drive / "fusion"), KITTI_ROOT=str(kitti_root),
               COLAB_LOCAL_KITTI=str(vm / "content" / "kitti"), SMOKE="0")
    source = FAKE_COLAB + "\nfrom IPython.display import display\n" + "\n".join(cells)
    return subprocess.run([sys.executable, "-c", source], cwd=vm, env=env, capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_colab_without_kitti_the_demo_notebook_reaches_its_demo_and_the_others_say_what_to_put_where(colab_vm):
    demo = run_notebook("00_demo.ipynb", colab_vm, steps_recorded=True)
    assert demo.returncode == 0, demo.stderr[-3000:]
    step = [line for line in demo.stdout.splitlines() if line.startswith("STEP ")]
    assert len(step) == 1 and step[0].startswith("STEP fusion.py --demo --demo-cache ")
    assert "--frame 000123" in step[0] and "mounted /content/drive" in demo.stdout
    for name in ("01_prepare_data.ipynb", "02_train_voxelnet.ipynb", "03_train_classifier.ipynb", "04_fuse.ipynb",
                 "05_paper_tables.ipynb"):
        proc = run_notebook(name, colab_vm)
        last = proc.stderr.strip().splitlines()[-1]
        assert proc.returncode == 1 and last.startswith(f"No KITTI at {colab_vm / 'drive' / 'kitti'}: put KITTI's"), \
            (name, proc.stderr[-2000:])


@pytest.mark.slow
def test_colab_with_kitti_on_drive_prepares_it_and_the_training_notebooks_want_a_gpu(official_root, tmp_path):
    """KITTI's unzipped folder on Drive: notebook 01 copies it to the VM's disk once and crops it; the
    training notebooks stop with the GPU sentence here (no GPU); fusing and the tables name the notebooks
    to run first."""
    prepare = run_notebook("01_prepare_data.ipynb", tmp_path, kitti_on_drive=official_root)
    assert prepare.returncode == 0, prepare.stderr[-3000:]
    assert (tmp_path / "content" / "kitti" / ".copied").is_file() and "in the camera's view" in prepare.stdout
    assert (tmp_path / "drive" / "fusion" / "crops" / "class_counts.png").is_file()
    for name in ("02_train_voxelnet.ipynb", "03_train_classifier.ipynb"):
        proc = run_notebook(name, tmp_path, kitti_on_drive=official_root)
        assert proc.returncode == 1 and proc.stderr.strip().splitlines()[-1] == colab.NO_GPU, proc.stderr[-2000:]
    for name in ("04_fuse.ipynb", "05_paper_tables.ipynb"):
        proc = run_notebook(name, tmp_path, kitti_on_drive=official_root)
        last = proc.stderr.strip().splitlines()[-1]
        assert proc.returncode == 1 and last.startswith("No trained voxelnet") and \
            "run notebook 02_train_voxelnet and 03_train_classifier first." in last, proc.stderr[-2000:]
