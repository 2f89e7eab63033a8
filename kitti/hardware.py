"""The one precision rule both networks follow on a CPU: bf16 where the CPU computes it natively."""
from pathlib import Path

# CPU flags (Linux /proc/cpuinfo) of native bf16 matrix work: Intel AMX (Sapphire Rapids on) and
# AVX-512 BF16 (Cooper Lake, AMD Zen 4 on). Elsewhere bf16 is emulated and slower than fp32
# (AVX2-only AMD EPYC: the paper config's training step 11.1 s in bf16 against 3.4 s in fp32).
NATIVE_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def cpu_fields(cpuinfo="/proc/cpuinfo"):
    """The first processor's fields of /proc/cpuinfo ({} where the system has none: macOS, Windows)."""
    path = Path(cpuinfo)
    fields = {}
    for line in (path.read_text(errors="replace").splitlines() if path.is_file() else []):
        if not line.strip():
            break                                   # the first processor's block ends here
        key, _, value = line.partition(":")
        fields[key.strip()] = value.strip()
    return fields


def cpu_flags(cpuinfo="/proc/cpuinfo"):
    """The CPU's feature flags; empty where the system does not list them."""
    return frozenset(cpu_fields(cpuinfo).get("flags", "").split())


def cpu_model(cpuinfo="/proc/cpuinfo"):
    return cpu_fields(cpuinfo).get("model name", "unknown CPU")


def cpu_precision(flags=None):
    """`auto` on a CPU: bf16 where it computes bf16 natively (NATIVE_BF16_FLAGS), else fp32."""
    flags = cpu_flags() if flags is None else flags
    return "bf16" if any(f in flags for f in NATIVE_BF16_FLAGS) else "fp32"


def gpu_precision(has_bf16):
    """`auto` on a GPU: bf16 where it has it (compute capability 8.0 and up), else fp16 with loss scaling."""
    return "bf16" if has_bf16 else "fp16"


SHOWN_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16")    # what a benchmark's reader needs


def cpu_summary():
    """The CPU's model and the flags that decide its matrix-product speed, for a benchmark's record."""
    flags = cpu_flags()
    return {"model": cpu_model(), "flags": [f for f in SHOWN_FLAGS if f in flags], "auto_precision": cpu_precision(flags)}
