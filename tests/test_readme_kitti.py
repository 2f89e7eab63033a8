"""The README's KITTI block, read from the README itself and run as written, in order, on a root laid out as
KITTI's zips unpack (no ImageSets/: every command takes the shipped standard splits), with tiny epochs."""
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

import kitti
from conftest import OFFICIAL_VAL_IDS

REPO = Path(__file__).resolve().parents[1]
# What a test adds to a command so that it runs in seconds and offline; the rest is the README's.
TINY = {
    "resnet_fastai.train": ["--arch", "resnet18", "--no-pretrained", "--stage1-epochs", "1", "--stage2-epochs", "1",
                            "--batch-size", "4", "--presize", "48", "--size", "32", "--lr-find-iters", "5",
                            "--workers", "0"],
    "voxelnet_keras.train": ["--epochs", "1", "--batch-size", "1"],
}


def readme_commands(heading="## On KITTI"):
    """The commands of the first bash block under `heading`: continuation lines joined, comments dropped."""
    section = (REPO / "README.md").read_text().split(f"\n{heading}\n", 1)[1]
    block = section.split("```bash\n", 1)[1].split("```", 1)[0]
    commands = []
    for line in block.replace("\\\n", " ").splitlines():
        words = shlex.split(line, comments=True)
        if words:
            commands.append(words)
    return commands


def runnable(words):
    """The command with this interpreter, the repository's scripts, and TINY's additions."""
    assert words[0] == "python", words
    if words[1] == "-m":
        return [sys.executable, *words[1:], *TINY.get(words[2], [])]
    return [sys.executable, str(REPO / words[1]), *words[2:]]


def test_the_block_is_what_this_test_knows():
    modules = [w[2] if w[1] == "-m" else w[1] for w in readme_commands()]
    assert modules == ["resnet_fastai.crops", "resnet_fastai.train", "voxelnet_keras.train", "voxelnet_keras.predict",
                       "kitti.eval", "fusion.py", "paper_tables.py"]


@pytest.mark.slow
def test_the_readme_kitti_block_runs_as_written_on_a_root_as_the_zips_unpack(official_root, tmp_path):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "kitti").symlink_to(official_root)
    env = dict(os.environ, PYTHONPATH=str(REPO), TF_CPP_MIN_LOG_LEVEL="2")
    for words in readme_commands():
        proc = subprocess.run(runnable(words), cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, (" ".join(words), proc.stderr[-3000:])
        if words[1] == "-m" and words[2] == "kitti.eval":
            assert "has no ImageSets/: split 'val' is the standard one" in proc.stderr
            assert "paper protocol" in proc.stdout
    assert sorted(p.stem for p in (tmp_path / "results" / "val").glob("0*.txt")) == list(OFFICIAL_VAL_IDS)
    assert (tmp_path / "outputs" / "000123.png").is_file()
    assert kitti.read_labels(tmp_path / "outputs" / "000123.txt", need_score=True) is not None
    assert (tmp_path / "tables" / "tables.md").is_file()
