"""Run folders, shared by both trainers: run.json holds a run's settings and the code's commit.
An --out holding other settings is refused (or reset with --overwrite); resuming with other code
is allowed, with a warning naming both commits."""
import json
import subprocess
import sys
from pathlib import Path

from .cli import fail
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
    Writes run.json (settings + commit); returns `out`."""
    out = Path(out)
    path = out / "run.json"
    commit = code_commit()
    if path.is_file():
        old = json.loads(path.read_text())
        old_commit = old.pop("commit", None)
        compared = lambda record: {k: v for k, v in record.items() if k not in free}
        if compared(old) != compared(json.loads(json.dumps(settings))):
            if not overwrite:
                fail(f"{out} holds a run with other settings ({path}); use another --out, "
                     "or --overwrite to start afresh")
            reset(out)
        elif old_commit != commit:
            print(f"warning: {out} was run with the code at commit {old_commit}; it continues with {commit}",
                  file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps({**settings, "commit": commit}, indent=2))
    return out
