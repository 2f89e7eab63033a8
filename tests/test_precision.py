"""One precision rule for every command: `auto`, resolved from the device (kitti.hardware)."""


def test_the_precision_rule_on_a_cpu_reads_its_flags(tmp_path):
    """auto on a CPU: bf16 where AMX or AVX-512 BF16 is listed, fp32 on an AVX2-only CPU and where
    no flags can be read."""
    from kitti.hardware import cpu_flags, cpu_precision
    epyc = "processor\t: 0\nmodel name\t: AMD EPYC 7B12\nflags\t\t: fpu sse2 avx avx2 fma\n"
    sapphire = "processor\t: 0\nflags\t\t: avx2 avx512f avx512_bf16 amx_tile amx_bf16 amx_int8\n"
    cooper = "flags\t\t: avx2 avx512f avx512_bf16\n"
    skylake = "flags\t\t: avx2 avx512f avx512bw avx512vl\n"
    answers = {}
    for name, text in {"epyc": epyc, "sapphire": sapphire, "cooper": cooper, "skylake": skylake}.items():
        (tmp_path / name).write_text(text)
        answers[name] = cpu_precision(cpu_flags(tmp_path / name))
    assert answers == {"epyc": "fp32", "sapphire": "bf16", "cooper": "bf16", "skylake": "fp32"}
    assert cpu_precision(cpu_flags(tmp_path / "missing")) == "fp32"
