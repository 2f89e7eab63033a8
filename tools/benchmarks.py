"""docs/benchmarks.md, rendered from the benchmark commands' JSON filed in docs/benchmarks/ (never by hand).

python -m tools.benchmarks RESULT.json [RESULT.json ...]    # file the results (each replaces its own row), render
"""
import json
import os
import platform
import sys
from pathlib import Path

from kitti.cli import command_parser, out_folder
from kitti.hardware import cpu_model
from kitti.io import write_text_atomic

DOCS = Path(__file__).resolve().parent.parent / "docs"
COMMANDS = ("voxelnet_keras.bench", "resnet_fastai.bench", "fusion", "gpu_check")
PAPER = {"voxelnet_ms": 253, "cnn_ms": 32, "epoch_hours": 4, "gpu": "Colab GPU (paper)"}


def machine():
    return f"{cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def result_name(result):
    """The JSON's name in benchmarks/: command, config (a config file by its stem) or arch, precision, middle."""
    config = result.get("config")
    parts = [result["command"].split(".")[0], Path(config).stem if config else result.get("arch"),
             result.get("precision"), result.get("middle")]
    return "_".join(str(p) for p in parts if p)


def read_result(path):
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path} not found: give the --json file a benchmark command wrote")
    try:
        result = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not JSON ({err})") from None
    if not isinstance(result, dict) or result.get("command") not in COMMANDS:
        raise ValueError(f"{path}: not a benchmark result (expected a \"command\" of {', '.join(COMMANDS)})")
    return result


def file_results(json_paths, docs=DOCS):
    """Each result into DOCS/benchmarks/ under its result_name (the machine added where it lacks one),
    then DOCS/benchmarks.md rendered from all of them."""
    results = [read_result(p) for p in json_paths]          # all checked before any is filed
    filed = Path(docs) / "benchmarks"
    filed.mkdir(parents=True, exist_ok=True)
    for result in results:
        result.setdefault("machine", machine())
        write_text_atomic(filed / f"{result_name(result)}.json", json.dumps(result, indent=2))
    write_text_atomic(Path(docs) / "benchmarks.md", render(sorted(filed.glob("*.json"))))


def render(paths):
    lines = ["# Benchmarks", "",
             "Rendered by `python -m tools.benchmarks J ...` from the JSON of `python -m voxelnet_keras.bench`,",
             "`python -m resnet_fastai.bench`, `python fusion.py ... --timing-json J` and `python -m tools.gpu_check`;",
             "each result replaces its own rows. Medians after a warm-up.", ""]
    for path in paths:
        r = json.loads(path.read_text())
        lines += [f"## {path.stem}", "", f"Machine: {r.get('machine', '?')}", ""]
        if r["command"] == "voxelnet_keras.bench":
            lines += ["The total is load + fov + voxelize + network + postprocess, the network run as `predict` runs it "
                      "(one function); vfe, middle and rpn split it, each timed alone.", "",
                      "| stage | ms | GFLOP |", "| --- | ---: | ---: |"]
            for stage, ms in r["ms"].items():
                g = r["gflop"].get(stage)
                lines.append(f"| {stage} | {ms:.1f} | {'' if g is None else f'{g:.1f}'} |")
            lines += ["", f"- paper: {PAPER['voxelnet_ms']} ms per frame on a {PAPER['gpu']}",
                      f"- end to end {r['ms']['total']:.0f} ms against a floor of {r['floor_ms']:.0f} ms "
                      f"({r['gflop']['total']:.0f} GFLOP at the {r['matmul_peak_tflops']:.2f} TFLOP/s matrix-product "
                      f"rate measured in the same run): **{r['ratio_to_floor']:.1f}x the floor**",
                      f"- middle layers `{r['middle']}`: {r['gflop']['middle']:.1f} GFLOP as run "
                      f"({r['gflop']['dense_middle_equivalent']:.0f} dense); median stored columns per layer "
                      f"{' / '.join(map(str, r['median_active_columns']))} of {r['grid_columns']}"
                      + (f"; RPN block 1 and its up-sampling {' / '.join(map(str, r['median_rpn_columns']))} of "
                         f"{r['rpn_grid_columns']}" if r.get("median_rpn_columns") else ""),
                      f"- training step, batch 1: {r.get('train_step_ms_batch1', float('nan')):.0f} ms",
                      f"- input pipeline on one core: {r['pipeline_frames_per_s']['one_core']:.1f} frames/s",
                      f"- peak resident memory: {r['peak_memory_mb']:.0f} MB",
                      f"- frames: {r['frames']} x {r['repeats']}, median {r['median_points_in_view']} points in view, "
                      f"{r['median_voxels']} voxels", ""]
        elif r["command"] == "resnet_fastai.bench":
            eager = f"; eager module {r['eager_ms_per_image']:.1f} ms" if "eager_ms_per_image" in r else ""
            lines += [f"- {r['arch']}, batch {r['batch_size']}, {r['precision']}: **{r['ms_per_image']:.1f} ms per crop** "
                      f"as `Classifier` runs it (frozen oneDNN graph on a CPU){eager} (paper: {PAPER['cnn_ms']} ms)", ""]
        elif r["command"] == "gpu_check":
            v, c = r["voxelnet"], r["classifier"]
            memory = lambda part: "-" if part["peak_memory_mb"] is None else f"{part['peak_memory_mb']:.0f} MB"
            lines += [f"- VoxelNet `{v['config']}` on {v['device']}, {v['precision']} (compute {v['compute_dtype']}): "
                      f"**{v['ms_per_step']:.0f} ms per training step** (batch 1), peak memory {memory(v)}",
                      f"- classifier {c['arch']} at {c['size']} px on {c['device']}, {c['precision']}: two epochs with "
                      f"lr_find in {c['seconds_two_epochs_with_lr_find']:.0f} s, peak memory {memory(c)}", ""]
        elif r["command"] == "fusion":
            lines += ["| stage | ms |", "| --- | ---: |"] + [f"| {k} | {v:.1f} |" for k, v in r["ms"].items()] + [""]
    return "\n".join(lines) + "\n"


def main(argv=None):
    p = command_parser("python -m tools.benchmarks",
                       "File benchmark results (the --json of the bench commands, fusion's --timing-json, the GPU "
                       "check's --json) into docs/benchmarks/ and render docs/benchmarks.md from all of them.",
                       "python -m tools.benchmarks vx.json clf.json")
    p.add_argument("results", nargs="+", help="JSON files the benchmark commands wrote")
    p.add_argument("--docs", type=out_folder, default="docs",
                   help="folder of benchmarks.md and of the filed results (benchmarks/ in it)")
    args = p.parse_args(argv)
    try:
        file_results(args.results, args.docs)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"filed {len(args.results)} result(s) in {Path(args.docs) / 'benchmarks'}; rendered "
          f"{Path(args.docs) / 'benchmarks.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
