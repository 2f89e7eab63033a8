"""The notebooks' Colab set-up cell, executed as Colab would run it on a fake `google.colab`
module (no network: pip is a recording script, the repository a local clone), and the step
runner that streams a child's output into the cell."""
import json
import os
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
    cell = build_notebooks.SETUP
    return cell.replace(f'REPO_URL = "{build_notebooks.REPO_URL}"', f'REPO_URL = "{repo_url}"')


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


def test_placeholder_repository_stops_with_one_sentence(tmp_path):
    proc, pip_args = run_cell(setup_cell(build_notebooks.REPO_URL), tmp_path)
    assert proc.returncode == 1 and pip_args is None
    assert proc.stderr.strip() == ("Set REPO_URL at the top of this cell to your fork of the repository, "
                                   "then run the cell again.")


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
    with pytest.raises(FileNotFoundError, match="neither training"):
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
