"""kitti.memory: freed tensors' memory is reused, not handed back to the kernel and faulted in again."""
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

# 20 steps that each hold a hundred 64 KiB tensors (6.4 MB) at once and free them: the minor page
# faults of the 20 steps after a first one, in a fresh interpreter with or without kitti.memory
STEPS = """
import resource, sys
import numpy as np
if sys.argv[1] == "keep":
    from kitti.memory import keep_freed_memory
    assert keep_freed_memory()
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
def step():
    return [np.ones(64 << 10, np.uint8) for _ in range(100)]
step()
before = faults()
for _ in range(20):
    step()
print(faults() - before)
"""


def page_faults(mode):
    out = subprocess.run([sys.executable, "-c", STEPS, mode], cwd=REPO, capture_output=True, text=True, check=True)
    return int(out.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc: Linux")
def test_a_steps_freed_tensors_are_reused_without_page_faults():
    """By default glibc gives the freed top of its heap back to the kernel once it passes 128 KiB, so
    every step faults most of its 1,600 pages of 4 KiB in again (20 steps: 32,000 faults on one kernel,
    19,520 on Linux 6.18 with glibc 2.36, where not every step's free reaches the trim); kept, the steps
    reuse the same memory and fault almost never (0 there)."""
    pages = 20 * 100 * (64 << 10) // 4096
    default, kept = page_faults("default"), page_faults("keep")
    assert default >= 0.5 * pages, default
    assert kept < 0.02 * pages, kept
