"""Every notebook runs top to bottom in smoke mode (synthetic data, tiny epochs), in order."""
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))
# in smoke mode the demo notebook fuses with the small runs the other notebooks make, so it runs last
SMOKE_ORDER = NOTEBOOKS[1:] + NOTEBOOKS[:1]


def build_module():
    import importlib.util
    spec = importlib.util.spec_from_file_location("build_notebooks", REPO / "notebooks" / "build_notebooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_notebooks_are_built_from_their_source():
    module = build_module()
    url = module.built_url()
    cells_of = module.notebooks(url)
    assert sorted(cells_of) == [p.name for p in NOTEBOOKS]
    for path in NOTEBOOKS:
        cells = [c.source for c in nbformat.read(path, as_version=4).cells]
        assert cells == cells_of[path.name], f"{path.name} is stale: run notebooks/build_notebooks.py"
    readme = (REPO / "README.md").read_text()
    assert module.readme_badges(url) in readme, "README's Colab table is stale: run notebooks/build_notebooks.py"


def test_no_placeholder_address_and_badges_only_for_a_known_repository(tmp_path):
    """Built without an address, nothing links to a repository that is not there; with one (a flag, or a
    GitHub origin in https or ssh form), every badge opens its notebook from that repository."""
    module = build_module()
    for path in [*NOTEBOOKS, REPO / "README.md"]:
        assert "OWNER" not in path.read_text() and "github.com/" + "x" not in path.read_text()
    assert module.github_url("git@github.com:someone/fusion.git") == "https://github.com/someone/fusion"
    assert module.github_url("https://github.com/someone/fusion/") == "https://github.com/someone/fusion"
    assert module.github_url("/work/main") is None and module.github_url("https://gitlab.com/a/b") is None
    table = module.readme_badges("https://github.com/someone/fusion")
    for path in NOTEBOOKS:
        assert f"colab.research.google.com/github/someone/fusion/blob/main/notebooks/{path.name})" in table
    assert "colab-badge.svg" not in module.readme_badges("") and "File > Open notebook > GitHub" in module.readme_badges("")
    assert 'REPO_URL = "https://github.com/someone/fusion"' in module.setup_cell("https://github.com/someone/fusion")


@pytest.mark.long
def test_every_notebook_runs_in_smoke_mode(tmp_path, monkeypatch):
    monkeypatch.setenv("SMOKE", "1")
    monkeypatch.setenv("NOTEBOOK_WORK", str(tmp_path))
    monkeypatch.setenv("REPO_ROOT", str(REPO))
    assert SMOKE_ORDER[-1].name == "00_demo.ipynb"
    for path in SMOKE_ORDER:
        nb = nbformat.read(path, as_version=4)
        NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(REPO / "notebooks")}}).execute()
    assert (tmp_path / "tables" / "tables.md").is_file()
    assert len(list((tmp_path / "demo_out").glob("*.png"))) == 2          # the demo's two pictures
