"""The tools around the product: the GPU check (`python -m tools.gpu_check`), the benchmark report
(`python -m tools.benchmarks`) and the demo's data and models (`python fusion.py --demo`)."""
