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


def test_cpu_fields_are_the_first_processors(tmp_path):
    from kitti.hardware import cpu_flags, cpu_model
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nmodel name\t: Intel(R) Xeon(R) Platinum 8480C\nflags\t\t: fpu avx2 amx_bf16\n\n"
                    "processor\t: 1\nmodel name\t: other\nflags\t\t: fpu\n")
    assert cpu_model(info) == "Intel(R) Xeon(R) Platinum 8480C" and cpu_flags(info) == {"fpu", "avx2", "amx_bf16"}
    assert cpu_model(tmp_path / "none") == "unknown CPU" and cpu_flags(tmp_path / "none") == frozenset()
