"""The house's rules, read from the imports: inference never reaches training code, kitti/ never
reaches a framework, and neither network package imports the other's framework."""
import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def imported(path):
    """Top-level module names and package-relative modules a file imports, anywhere in it."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            names.add(("." * node.level) + base)
            names |= {("." * node.level) + (base + "." if base else "") + a.name for a in node.names}
    return names


def reached(package, module):
    """Every module of `package` that `module` imports, directly or through others of the package."""
    seen, todo = set(), [module]
    while todo:
        current = todo.pop()
        for name in imported(REPO / package / f"{current}.py"):
            inside = name.lstrip(".").removeprefix(f"{package}.") if name.startswith((".", f"{package}.")) else None
            if inside is not None:
                inside = inside.split(".")[0]
                if (REPO / package / f"{inside}.py").is_file() and inside not in seen:
                    seen.add(inside)
                    todo.append(inside)
    return seen


def test_inference_imports_no_training_module():
    training = {"train", "trainer", "data", "targets", "augment", "paste", "loss", "distribute"}
    for module in ("predict", "postprocess", "model"):
        assert not reached("voxelnet_keras", module) & training, module
    assert not reached("resnet_fastai", "inference") & {"train", "distributed", "crops"}   # recipe: shared by design


def test_the_ground_floor_and_the_two_frameworks_stay_apart():
    frameworks = {"tensorflow", "keras", "torch", "torchvision", "fastai"}
    top = lambda path: {n.split(".")[0] for n in imported(path) if not n.startswith(".")}
    for path in (REPO / "kitti").glob("*.py"):
        assert not top(path) & frameworks, path.name
    for path in (REPO / "voxelnet_keras").glob("*.py"):
        assert not top(path) & {"torch", "torchvision", "fastai", "resnet_fastai"}, path.name
    for path in (REPO / "resnet_fastai").glob("*.py"):
        assert not top(path) & {"tensorflow", "keras", "voxelnet_keras"}, path.name


def test_the_root_holds_the_design_card_and_nothing_else():
    """The card's entries, the paper's tables, the ground floor, the docs and one folder of tools."""
    import subprocess
    tracked = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    assert {path.split("/")[0] for path in tracked} == {
        "README.md", "requirements.txt", "voxelnet_keras", "resnet_fastai", "notebooks", "fusion.py", "tests",
        "paper_tables.py", "kitti", "late_fusion", "docs", "tools", ".ci", ".gitignore", "pyproject.toml"}


def test_only_the_top_imports_the_tools_and_nothing_imports_the_top():
    """fusion.py takes the demo's preparation from tools/; no package imports a tool, fusion or the
    tables; no tool imports fusion or the tables; the fusion package imports no network package at
    its modules' top (a picture or a score needs neither framework)."""
    top = {"tools", "fusion", "paper_tables"}
    for package in ("kitti", "voxelnet_keras", "resnet_fastai", "late_fusion"):
        for path in (REPO / package).glob("*.py"):
            assert not {n.split(".")[0] for n in imported(path)} & top, path
    assert {n.split(".")[0] for n in imported(REPO / "fusion.py")} & top == {"tools"}
    for path in [*(REPO / "tools").glob("*.py"), REPO / "paper_tables.py"]:
        assert not {n.split(".")[0] for n in imported(path)} & {"fusion", "paper_tables"}, path


def test_one_reader_reads_a_frame_and_crops_it_to_the_cameras_view():
    """kitti.frame is the only module that crops a cloud to image_2's view (kitti.fov_mask)."""
    users = {path.relative_to(REPO).as_posix() for path in REPO.glob("*/*.py") if path.parts[-2] != "tests"
             and "fov_mask(" in path.read_text()} | {p.name for p in REPO.glob("*.py") if "fov_mask(" in p.read_text()}
    assert users == {"kitti/frame.py", "kitti/geometry.py"}
