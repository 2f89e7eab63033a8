"""The README is a front door: short, with its picture, and every link into docs/ resolves; the
project speaks of itself (no tracker numbers)."""
import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()


def test_the_readme_is_short_and_shows_the_demo():
    assert len(README.splitlines()) <= 250
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", README)
    assert pictures and all((REPO / p).is_file() and (REPO / p).stat().st_size < 400_000 for p in pictures)
    for section in ("## Quick start", "## Results card", "## Colab", "## On KITTI", "## The paper's tables",
                    "## Deviations from the paper", "## What lives where", "## Licence and citation"):
        assert section in README, section


def test_every_link_into_docs_resolves():
    links = re.findall(r"\]\(((?:\.\./)?docs/[^)#]+)", README)
    assert len(set(links)) >= 3
    for link in links:
        assert (REPO / link).is_file(), link
    for doc in (REPO / "docs").glob("*.md"):
        for link in re.findall(r"\]\(([^)#:]+\.md)", doc.read_text()):
            assert (doc.parent / link).resolve().is_file(), f"{doc.name}: {link}"


def test_no_tracker_numbers_anywhere():
    found = subprocess.run(["git", "grep", "-n", "-E", "[Ii]ssue[- ]?#?[0-9]+"], cwd=REPO, capture_output=True,
                           text=True).stdout
    assert found == "", found


def test_docs_config_md_is_generated_from_the_key_table_and_covers_every_key():
    """Every value of every built-in config has its row (a new key without one fails here), and
    docs/config.md is the table as the code writes it."""
    import json
    from voxelnet_keras import config_keys
    from voxelnet_keras.config import CONFIG_DIR, load_config
    for path in CONFIG_DIR.glob("*.json"):
        for key in [*config_keys.leaves(load_config(path.stem)), *config_keys.leaves(json.loads(path.read_text()))]:
            assert config_keys.row_of(key) is not None, f"{path.name}: {key} has no row in config_keys.KEYS"
    assert (REPO / "docs" / "config.md").read_text() == config_keys.markdown(), \
        "docs/config.md is stale: python -m voxelnet_keras.config_keys"
