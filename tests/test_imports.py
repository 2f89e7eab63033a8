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
    training = {"train", "data", "targets", "augment", "loss", "distribute"}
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
