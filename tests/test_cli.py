"""One convention for every command: --help names the command as it is run, shows defaults and
ends with an example; a usage error is one line on stderr and exit status 2."""
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
COMMANDS = {"python fusion.py": ["fusion.py"], "python paper_tables.py": ["paper_tables.py"],
            "python gpu_check.py": ["gpu_check.py"], "python -m kitti.eval": ["-m", "kitti.eval"],
            "python -m kitti.synth": ["-m", "kitti.synth"],
            "python -m voxelnet_keras.train": ["-m", "voxelnet_keras.train"],
            "python -m voxelnet_keras.predict": ["-m", "voxelnet_keras.predict"],
            "python -m voxelnet_keras.bench": ["-m", "voxelnet_keras.bench"],
            "python -m resnet_fastai.crops": ["-m", "resnet_fastai.crops"],
            "python -m resnet_fastai.train": ["-m", "resnet_fastai.train"],
            "python -m resnet_fastai.bench": ["-m", "resnet_fastai.bench"]}


def run(args):
    return subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("prog", list(COMMANDS))
def test_help_names_the_command_shows_defaults_and_an_example(prog):
    proc = run([*COMMANDS[prog], "--help"])
    assert proc.returncode == 0
    assert proc.stdout.startswith(f"usage: {prog} ")
    assert "(default: " in proc.stdout
    example = proc.stdout.split("example:\n", 1)[1].strip()
    assert example.startswith(prog), example


@pytest.mark.parametrize("prog", list(COMMANDS))
def test_a_usage_error_is_one_line_and_exit_2(prog):
    proc = run([*COMMANDS[prog], "--no-such-option"])
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and f"`{prog} --help`" in lines[0], proc.stderr


@pytest.mark.parametrize("args, needle", [(["--frame", "000001", "--split", "val"], "either --frame"),
                                          (["--frame", "000001", "--eval"], "give --split")])
def test_fusion_refuses_options_that_cannot_go_together(args, needle):
    proc = run(["fusion.py", *args])
    assert proc.returncode == 2 and needle in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
