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


DOCS = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")
QUOTED_SECTION = re.compile(r"(?:[Ss]ee|[Ii]n|[Uu]nder|[Ss]ection|SPEC) \"([A-Z][^\"]{2,80})\"")


def slug(heading):
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def headings(path):
    return [line.lstrip("#").strip() for line in path.read_text().splitlines() if line.startswith("#")]


def test_every_relative_link_and_quoted_section_resolves():
    """Every relative link of the README and docs/ (docs/dev/ included) names a file that is there, and
    its #anchor a heading of it; every section named in quotes ('see "X"') is a heading somewhere."""
    everywhere = {h for doc in DOCS for h in headings(doc)}
    links = 0
    for doc in DOCS:
        text = doc.read_text()
        for target in LINK.findall(text):
            if re.match(r"[a-z]+:", target):
                continue
            path, _, anchor = target.partition("#")
            resolved = (doc.parent / path).resolve() if path else doc
            assert resolved.exists(), f"{doc.relative_to(REPO)}: link {target}"
            if anchor and resolved.suffix == ".md":
                assert anchor in {slug(h) for h in headings(resolved)}, f"{doc.relative_to(REPO)}: anchor {target}"
            links += 1
        for name in QUOTED_SECTION.findall(text):
            assert name in everywhere, f"{doc.relative_to(REPO)}: section \"{name}\" is no heading"
    assert links > 30


def test_the_experiment_log_is_linked_from_the_readme_once_and_the_card_is_short():
    assert len(re.findall(r"\]\(docs/dev/experiments\.md[)#]", README)) == 1
    card = README.split("\n## Results card\n", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in card.splitlines() if line.startswith("| ") and not line.startswith(("| what ", "| ---"))]
    assert 1 <= len(rows) <= 8


def test_no_tracker_numbers_anywhere():
    found = subprocess.run(["git", "grep", "-n", "-E", "[Ii]ssue[- ]?#?[0-9]+"], cwd=REPO, capture_output=True,
                           text=True).stdout
    assert found == "", found


def test_docs_config_md_is_generated_from_the_key_table_and_covers_every_key():
    """Every value of every built-in config has its row (a new key without one fails here), and
    docs/config.md is the table as the code writes it."""
    import json
    from voxelnet_keras import config_doc, config_keys
    from voxelnet_keras.config import CONFIG_DIR, load_config
    for path in CONFIG_DIR.glob("*.json"):
        for key in [*config_keys.leaves(load_config(path.stem)), *config_keys.leaves(json.loads(path.read_text()))]:
            assert config_keys.row_of(key) is not None, f"{path.name}: {key} has no row in config_keys.KEYS"
    assert (REPO / "docs" / "config.md").read_text() == config_doc.markdown(), \
        "docs/config.md is stale: python -m voxelnet_keras.config_doc"
