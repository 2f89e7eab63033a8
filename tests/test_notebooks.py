"""Every notebook runs top to bottom in smoke mode (synthetic data, tiny epochs), in order."""
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))
# in smoke mode the demo notebook fuses with the small runs the other notebooks make, so it runs last
SMOKE_ORDER = NOTEBOOKS[1:] + NOTEBOOKS[:1]


def test_notebooks_are_built_from_their_source():
    import importlib.util
    spec = importlib.util.spec_from_file_location("build_notebooks", REPO / "notebooks" / "build_notebooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert sorted(module.NOTEBOOKS) == [p.name for p in NOTEBOOKS]
    for path in NOTEBOOKS:
        cells = [c.source for c in nbformat.read(path, as_version=4).cells]
        assert cells == module.NOTEBOOKS[path.name], f"{path.name} is stale: run notebooks/build_notebooks.py"
    readme = (REPO / "README.md").read_text()
    assert module.readme_badges() in readme, "README's Colab badges are stale: run notebooks/build_notebooks.py"
    for path in NOTEBOOKS:      # each badge opens its notebook from the repository the set-up cell clones
        assert f"{module.REPO_URL.removeprefix('https://github.com/')}/blob/main/notebooks/{path.name})" in readme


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
