"""One convention for every command: --help names the command as it is run, shows defaults and
ends with an example; a usage error is one line on stderr and exit status 2."""
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import run_without_frameworks, stderr_lines

REPO = Path(__file__).resolve().parents[1]
COMMANDS = {"python fusion.py": ["fusion.py"], "python paper_tables.py": ["paper_tables.py"],
            "python -m tools.gpu_check": ["-m", "tools.gpu_check"],
            "python -m tools.benchmarks": ["-m", "tools.benchmarks"], "python -m kitti.eval": ["-m", "kitti.eval"],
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


def option_helps(text):
    """{option: its help text on one line} from a --help page."""
    section = text.split("options:\n", 1)[1].split("\nexample:", 1)[0]
    blocks, current = {}, None
    for line in section.splitlines():
        m = re.match(r"  (-\w, )?(--[\w-]+)", line)
        if m:
            current = m.group(2)
            blocks[current] = line[m.end():]
        elif current:
            blocks[current] += " " + line.strip()
    return {k: " ".join(v.split()) for k, v in blocks.items()}


PRECISION_COMMANDS = {"python fusion.py", "python -m tools.gpu_check", "python -m voxelnet_keras.train",
                      "python -m voxelnet_keras.predict", "python -m voxelnet_keras.bench",
                      "python -m resnet_fastai.train", "python -m resnet_fastai.bench"}


@pytest.mark.parametrize("prog", list(COMMANDS))
def test_one_flag_vocabulary_in_every_help(prog):
    """--batch-size and --repeats everywhere; a default said once, never "None"; --precision
    with auto as its default wherever a command has it."""
    helps = option_helps(run([*COMMANDS[prog], "--help"]).stdout)
    for option, text in helps.items():
        assert "(default: None)" not in text and text.count("(default") <= 1, f"{option}: {text}"
        assert not re.fullmatch(r"--(bs|batch|batchsize|repeat|n-repeats)", option), option
    assert ("--precision" in helps) == (prog in PRECISION_COMMANDS)
    if "--precision" in helps:
        assert re.search(r"\(default: auto\)|auto in every built-in config", helps["--precision"]), helps["--precision"]


def test_the_demo_shows_the_readmes_frame_unless_given_another():
    from fusion import DEMO_FRAME, parse_args
    assert parse_args(["--demo"]).frame == DEMO_FRAME == "000123"
    assert parse_args(["--demo", "--frame", "000007"]).frame == "000007"


@pytest.mark.parametrize("prog", list(COMMANDS))
def test_a_usage_error_is_one_line_and_exit_2(prog):
    proc = run([*COMMANDS[prog], "--no-such-option"])
    assert proc.returncode == 2
    lines = stderr_lines(proc)
    assert len(lines) == 1 and lines[0].startswith("error: ") and f"`{prog} --help`" in lines[0], proc.stderr


@pytest.mark.parametrize("args, needle", [(["--frame", "000001", "--split", "val"], "either --frame"),
                                          (["--frame", "000001", "--eval"], "give --split")])
def test_fusion_refuses_options_that_cannot_go_together(args, needle):
    proc = run(["fusion.py", *args])
    assert proc.returncode == 2 and needle in proc.stderr and len(stderr_lines(proc)) == 1


def _one_line_exit_2(proc, needle):
    lines = stderr_lines(proc)
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-1500:])
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], proc.stderr[-1500:]


@pytest.fixture(scope="module")
def bad(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    (root / "ghost.txt").write_text("999999\n")
    (root / "typo.json").write_text('{"base": "small", "train": {"lr_drop": 3}}')
    (root / "ten.json").write_text('{"base": "small", "train": {"epochs": "ten"}}')
    (root / "threshold.json").write_text('{"base": "small", "inference": {"score_threshold": "0.9"}}')
    (root / "high.json").write_text('{"base": "small", "inference": {"score_threshold": 9.5}}')
    (root / "loss.json").write_text('{"base": "small", "loss": {"classification": "focall"}}')
    from voxelnet_keras.config import load_config
    whole = load_config("paper")
    whole["train"]["batch_size"] = [2]                  # a whole config (as a run writes) with a list for a number
    (root / "whole.json").write_text(json.dumps(whole))
    (root / "broken.json").write_text('{"base": "small", ')
    (root / "afile").write_text("not a folder\n")
    (root / "unlabelled" / "training" / "label_2").mkdir(parents=True)     # only has_labels reads this root
    (root / "unlabelled" / "training" / "label_2" / "000000.txt").write_text("")
    (root / "unlabelled" / "two.txt").write_text("000000\n000001\n")
    (root / "crops").mkdir()
    (root / "garbage.weights.h5").write_bytes(bytes(range(256)) * 8)
    return root


@pytest.fixture(scope="module")
def broken_root(sample_root, tmp_path_factory):
    """The sample frames (linked), with frame 000001's labels and 000002's scan malformed."""
    root = tmp_path_factory.mktemp("broken")
    for kind in ("velodyne", "image_2", "calib", "label_2"):
        (root / "training" / kind).mkdir(parents=True)
        for f in (sample_root / "training" / kind).iterdir():
            (root / "training" / kind / f.name).symlink_to(f)
    (root / "training" / "label_2" / "000001.txt").unlink()
    (root / "training" / "label_2" / "000001.txt").write_text("Car 0.00 0 -1.5 10 20 30\n")
    (root / "training" / "velodyne" / "000002.bin").unlink()
    (root / "training" / "velodyne" / "000002.bin").write_bytes(b"\0" * 20)
    (root / "one.txt").write_text("000000\n000001\n")
    (root / "two.txt").write_text("000000\n000002\n")
    return root


@pytest.mark.parametrize("split, needle", [("one.txt", "000001.txt, line 1: 7 fields"),
                                           ("two.txt", "000002.bin: velodyne scan is 20 bytes")])
def test_train_names_a_malformed_frame_before_writing(broken_root, split, needle, tmp_path):
    out = tmp_path / "out"
    proc = run(["-m", "voxelnet_keras.train", "--config", "small", "--data-root", str(broken_root), "--split",
                str(broken_root / split), "--out", str(out), "--epochs", "1"])
    _one_line_exit_2(proc, needle)
    assert not out.exists()


USER_ERRORS = [
    ("train: no data root", ["-m", "voxelnet_keras.train", "--data-root", "{bad}/nowhere", "--out", "{out}"],
     "does not exist"),
    ("train: no such split", ["-m", "voxelnet_keras.train", "--data-root", "{sample}", "--split", "nosuch",
                              "--out", "{out}"], "split 'nosuch'"),
    ("train: a frame not there", ["-m", "voxelnet_keras.train", "--data-root", "{sample}", "--split",
                                  "{bad}/ghost.txt", "--out", "{out}"], "999999 is not in data root"),
    ("train: misspelt config key", ["-m", "voxelnet_keras.train", "--config", "{bad}/typo.json", "--data-root",
                                    "{sample}", "--split", "sample", "--out", "{out}"], "did you mean 'train.lr_drop_epoch'"),
    ("train: batch and accumulation", ["-m", "voxelnet_keras.train", "--data-root", "{sample}", "--split", "sample",
                                       "--batch-size", "3", "--accum-steps", "2", "--out", "{out}"], "not a multiple"),
    ("bench: no data root", ["-m", "voxelnet_keras.bench", "--data-root", "{bad}/nowhere", "--json", "{out}/b.json"],
     "does not exist"),
    ("bench: weights that are not HDF5", ["-m", "voxelnet_keras.bench", "--data-root", "{sample}", "--weights",
                                          "{bad}/garbage.weights.h5", "--json", "{out}/b.json"], "cannot read the file"),
    ("train: multiworker without TF_CONFIG", ["-m", "voxelnet_keras.train", "--data-root", "{sample}", "--split",
                                              "sample", "--strategy", "multiworker", "--out", "{out}"], "needs TF_CONFIG"),
    ("predict: no weights", ["-m", "voxelnet_keras.predict", "--weights", "{bad}/none.weights.h5", "--data-root",
                             "{sample}", "--split", "sample", "--out", "{out}"], "not found"),
    ("predict: a folder without weights", ["-m", "voxelnet_keras.predict", "--weights", "{bad}", "--data-root",
                                           "{sample}", "--split", "sample", "--out", "{out}"],
     "voxelnet.weights.h5 not found"),
    ("predict: no data root", ["-m", "voxelnet_keras.predict", "--weights", "{bad}/none.weights.h5", "--data-root",
                               "{bad}/nowhere", "--split", "sample", "--out", "{out}"], "does not exist"),
    ("classifier: no crops", ["-m", "resnet_fastai.train", "--crops", "{bad}/crops", "--out", "{out}"],
     "not a folder of class subfolders"),
    ("classifier: bad rate", ["-m", "resnet_fastai.train", "--crops", "{bad}/crops", "--stage1-lr", "fast",
                              "--out", "{out}"], "expected a number"),
    ("crops: no data root", ["-m", "resnet_fastai.crops", "--data-root", "{bad}/nowhere", "--out", "{out}"],
     "does not exist"),
    ("eval: no labels", ["-m", "kitti.eval", "--gt-dir", "{bad}/nowhere", "--det-dir", "{bad}"], "nowhere"),
    ("paper tables: frames without labels", ["paper_tables.py", "--voxelnet-run", "{bad}/v", "--classifier-run",
                                             "{bad}/c", "--data-root", "{bad}/unlabelled", "--split",
                                             "{bad}/unlabelled/two.txt", "--out", "{out}"],
     "which the tables score: 1 of its 2 frame(s) without a label file"),
    ("crops: frames without labels", ["-m", "resnet_fastai.crops", "--data-root", "{bad}/unlabelled", "--split",
                                      "{bad}/unlabelled/two.txt", "--out", "{out}"],
     "whose labelled boxes are cropped: 1 of its 2 frame(s) without a label file"),
    ("paper tables: no runs", ["paper_tables.py", "--voxelnet-run", "{bad}/v", "--classifier-run", "{bad}/c",
                               "--data-root", "{sample}", "--split", "sample", "--out", "{out}"], "finished training run"),
]
TRAIN = ["-m", "voxelnet_keras.train", "--data-root", "{sample}", "--split", "sample", "--out", "{out}"]
BAD_VALUES = [   # values of the wrong kind or outside their range, refused before anything is written
    ("train: epochs 'ten' in a config", TRAIN + ["--config", "{bad}/ten.json"], "'train.epochs' is 'ten'; expected a number"),
    ("train: a string threshold in a config", TRAIN + ["--config", "{bad}/threshold.json"],
     "'inference.score_threshold' is '0.9'; expected a number"),
    ("train: a threshold above 1 in a config", TRAIN + ["--config", "{bad}/high.json"],
     "'inference.score_threshold' is 9.5; must be in [0, 1]"),
    ("train: a loss the code does not have", TRAIN + ["--config", "{bad}/loss.json"], "one of eq_1_8, focal"),
    ("train: a whole config with a list for a number", TRAIN + ["--config", "{bad}/whole.json"], "'train.batch_size' is [2]"),
    ("train: a config that is not JSON", TRAIN + ["--config", "{bad}/broken.json"], "not JSON"),
    ("train: --epochs -3", TRAIN + ["--epochs", "-3"], "'-3': must be at least 1"),
    ("train: --batch-size 0", TRAIN + ["--batch-size", "0"], "'0': must be at least 1"),
    ("train: --epochs ten", TRAIN + ["--epochs", "ten"], "'ten' is not an integer"),
    ("train: --seed -1", TRAIN + ["--seed", "-1"], "'-1': must be in 0..2**32-1"),
    ("seeds: a config that does not exist", ["-m", "tools.seeds", "--config", "nope", "--data-root", "{sample}",
                                             "--out", "{out}"], "no VoxelNet config 'nope'"),
    ("seeds: an inference config with a typo", ["-m", "tools.seeds", "--inference-config", "{bad}/typo.json",
                                                "--data-root", "{sample}", "--out", "{out}"], "did you mean"),
    ("seeds: --seeds 0 -1", ["-m", "tools.seeds", "--data-root", "{sample}", "--out", "{out}", "--seeds", "0", "-1"],
     "'-1': must be in 0..2**32-1"),
    ("train: --out a file", ["-m", "voxelnet_keras.train", "--data-root", "{sample}", "--out", "{bad}/afile"], "is a file"),
    ("predict: --score-threshold 2", ["-m", "voxelnet_keras.predict", "--weights", "{bad}/w.weights.h5", "--data-root",
                                      "{sample}", "--split", "sample", "--out", "{out}", "--score-threshold", "2"],
     "must be in [0, 1]"),
    ("predict: --out a file", ["-m", "voxelnet_keras.predict", "--weights", "{bad}/w.weights.h5", "--data-root",
                               "{sample}", "--split", "sample", "--out", "{bad}/afile"], "is a file"),
    ("bench: --repeats 0", ["-m", "voxelnet_keras.bench", "--data-root", "{sample}", "--repeats", "0", "--json",
                            "{out}/b.json"], "must be at least 1"),
    ("synth: --frames 0", ["-m", "kitti.synth", "--out", "{out}", "--frames", "0"], "must be at least 1"),
    ("synth: --out a file", ["-m", "kitti.synth", "--out", "{bad}/afile", "--frames", "2"], "is a file"),
    ("synth: --test-frames all", ["-m", "kitti.synth", "--out", "{out}", "--frames", "4", "--test-frames", "4"],
     "must be under --frames 4"),
    ("fusion: --repeats 0", ["fusion.py", "--frame", "000001", "--repeats", "0", "--out", "{out}"], "must be at least 1"),
    ("fusion: --darken -1", ["fusion.py", "--frame", "000001", "--darken", "-1", "--out", "{out}"], "positive number"),
    ("fusion: --out a file", ["fusion.py", "--frame", "000001", "--out", "{bad}/afile"], "is a file"),
    ("crops: --per-class 0", ["-m", "resnet_fastai.crops", "--data-root", "{sample}", "--out", "{out}",
                              "--per-class", "0"], "must be at least 1"),
    ("crops: --out a file", ["-m", "resnet_fastai.crops", "--data-root", "{sample}", "--out", "{bad}/afile"], "is a file"),
    ("classifier: --batch-size 0", ["-m", "resnet_fastai.train", "--crops", "{bad}/crops", "--out", "{out}",
                                    "--batch-size", "0"], "must be at least 1"),
    ("classifier: --stage1-epochs -1", ["-m", "resnet_fastai.train", "--crops", "{bad}/crops", "--out", "{out}",
                                        "--stage1-epochs", "-1"], "must be 0 or more"),
    ("classifier: --seed 2**32", ["-m", "resnet_fastai.train", "--crops", "{bad}/crops", "--out", "{out}",
                                  "--seed", "4294967296"], "must be in 0..2**32-1"),
    ("classifier: --out a file", ["-m", "resnet_fastai.train", "--crops", "{bad}/crops", "--out", "{bad}/afile"], "is a file"),
    ("classifier bench: --batch-size 0", ["-m", "resnet_fastai.bench", "--batch-size", "0", "--json", "{out}/b.json"],
     "must be at least 1"),
    ("classifier bench: --arch resnet9", ["-m", "resnet_fastai.bench", "--arch", "resnet9", "--json", "{out}/b.json"],
     "invalid choice: 'resnet9' (choose from 'resnet18', 'resnet34', 'resnet50', 'resnet101')"),
    ("classifier bench: --json below a file", ["-m", "resnet_fastai.bench", "--json", "{bad}/afile/b.json"],
     "afile is a file, so nothing can be written below it"),
    ("train: --out below a file", ["-m", "voxelnet_keras.train", "--data-root", "{sample}", "--out", "{bad}/afile/run"],
     "afile is a file, so nothing can be written below it"),
    ("eval: --json a folder", ["-m", "kitti.eval", "--gt-dir", "{sample}/training/label_2", "--det-dir", "{bad}",
                               "--json", "{bad}"], "is a folder; name the file to write"),
    ("benchmarks: not a result", ["-m", "tools.benchmarks", "{bad}/typo.json"], "not a benchmark result"),
    ("benchmarks: not JSON", ["-m", "tools.benchmarks", "{bad}/broken.json"], "not JSON"),
    ("paper tables: --out a file", ["paper_tables.py", "--voxelnet-run", "{bad}/v", "--classifier-run", "{bad}/c",
                                    "--data-root", "{sample}", "--split", "sample", "--out", "{bad}/afile"], "is a file"),
]
USER_ERRORS += BAD_VALUES


@pytest.mark.parametrize("case, args, needle", [pytest.param(*c, id=c[0]) for c in USER_ERRORS])
def test_user_errors_are_one_line_exit_2_and_write_nothing(case, args, needle, bad, sample_root, tmp_path):
    """Each is said in one line, exit 2, before TensorFlow or torch loads and before --out is made."""
    out = tmp_path / "out"
    proc = run_without_frameworks([a.format(bad=bad, sample=sample_root, out=out) for a in args])
    _one_line_exit_2(proc, needle)
    assert "Traceback" not in proc.stderr
    if not case.startswith("eval"):
        assert not out.exists(), f"{case}: wrote {sorted(out.iterdir())}"


def test_benchmark_results_are_named_by_the_config_stem():
    from tools.benchmarks import result_name
    bench = {"command": "voxelnet_keras.bench", "precision": "bf16", "middle": "sparse"}
    assert result_name({**bench, "config": "paper"}) == "voxelnet_keras_paper_bf16_sparse"    # a file in docs/benchmarks/
    # a config given as a path is named by its stem: no folders made under docs/benchmarks/
    assert result_name({**bench, "config": "/home/me/configs/wide.json"}) == "voxelnet_keras_wide_bf16_sparse"
    assert result_name({"command": "resnet_fastai.bench", "arch": "resnet101", "precision": "fp32"}) \
        == "resnet_fastai_resnet101_fp32"


def test_benchmark_results_are_filed_once_and_rendered(tmp_path):
    """tools.benchmarks files each result under its name (a rerun replaces its row) and renders the report."""
    result = tmp_path / "fusion.json"
    for total in (120.0, 95.5):
        result.write_text(json.dumps({"command": "fusion", "precision": "fp32", "ms": {"network": total, "total": total}}))
        assert run(["-m", "tools.benchmarks", str(result), "--docs", str(tmp_path / "docs")]).returncode == 0
    assert [p.name for p in (tmp_path / "docs" / "benchmarks").iterdir()] == ["fusion_fp32.json"]
    report = (tmp_path / "docs" / "benchmarks.md").read_text()
    assert "| total | 95.5 |" in report and "120.0" not in report and "Machine: " in report
