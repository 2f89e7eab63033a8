"""Run folders, shared by both trainers: run.json holds a run's settings and the code's commit.
An --out holding other settings is refused (or reset with --overwrite); resuming with other code
is allowed, with a warning naming both commits."""
import json
import subprocess
import sys
from pathlib import Path

from .io import write_text_atomic

REPO = Path(__file__).resolve().parents[1]


def code_commit(repo=REPO):
    """The checkout's commit, "+changes" when the tree differs from it; None outside git."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, timeout=10)
        if head.returncode:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.TimeoutExpired):
        return None
    return head.stdout.strip() + ("+changes" if dirty else "")


def prepare_run_dir(out, settings, overwrite, reset, free=()):
    """Make `out` the folder of a run with these settings; `reset(out)` clears a run with other
    settings when `overwrite` is given; keys in `free` (a run's length) may change on a resume.
    Writes run.json (settings + commit); returns `out`. Another run's folder without `overwrite`: ValueError."""
    out = Path(out)
    path = out / "run.json"
    commit = code_commit()
    if path.is_file():
        old = json.loads(path.read_text())
        old_commit = old.pop("commit", None)
        compared = lambda record: {k: v for k, v in record.items() if k not in free}
        if compared(old) != compared(json.loads(json.dumps(settings))):
            if not overwrite:
                raise ValueError(f"{out} holds a run with other settings ({path}); use another --out, "
                                 "or --overwrite to start afresh")
            reset(out)
        elif old_commit != commit:
            print(f"warning: {out} was run with the code at commit {old_commit}; it continues with {commit}",
                  file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps({**settings, "commit": commit}, indent=2))
    return out


def in_run(path, name):
    """A weights file, or the training run's folder that holds it as `name`."""
    path = Path(path)
    return path / name if path.is_dir() else path


def file_stamp(path):
    """A file's resolved path, size and modification time: what tells a result folder its inputs changed."""
    path = Path(path).resolve()
    stat = path.stat()
    return {"path": str(path), "bytes": stat.st_size, "modified_ns": stat.st_mtime_ns}


class ResultLog:
    """Which frames of a results folder are complete, so a rerun with the same --out does no frame twice:
    OUT/results.json holds the settings the results were made with, OUT/done.log the frames finished under
    them, one a line, appended once each frame's files are written (several --shard processes may append
    to one folder). Other settings than the stored ones start the log afresh: every frame is redone."""

    def __init__(self, out, settings):
        self.out = Path(out)
        self.settings = json.loads(json.dumps(settings))
        path, done = self.out / "results.json", self.out / "done.log"
        same = path.is_file() and json.loads(path.read_text()) == self.settings
        if same and done.is_file():
            self.done = {line for line in done.read_text().split("\n") if len(line) == 6 and line.isdigit()}
        else:
            if path.is_file():
                print(f"note: {self.out} holds results made with other settings ({path}); every frame is redone",
                      file=sys.stderr)
            self.out.mkdir(parents=True, exist_ok=True)
            write_text_atomic(path, json.dumps(self.settings, indent=2))
            write_text_atomic(done, "")
            self.done = set()

    def todo(self, ids):
        """The ids not yet finished; says how many were (skipped)."""
        left = [i for i in ids if i not in self.done]
        if len(left) < len(ids):
            print(f"{len(ids) - len(left)} of {len(ids)} frames already complete in {self.out} "
                  "(same settings): skipped")
        return left

    def finished(self, frame_id):
        with open(self.out / "done.log", "a") as f:
            f.write(f"{frame_id}\n")
        self.done.add(frame_id)
