"""How the process's C allocator treats freed memory, for the frameworks' large tensors (glibc only).

glibc's malloc serves every block above a threshold (128 KiB at first, raised only as mmapped blocks
are freed) with its own mmap and unmaps it on free, and gives the freed top of its heap back to the
kernel: a training step that allocates the same few hundred tensors of 0.1-3 MB each time pays a
fresh page fault (a zeroed 4 KiB page) for every page of every one. On a 2-core AMD EPYC the demo
recipe's step spent 43% of its CPU time in the kernel that way (about 2,500 mmap + munmap and
220,000 page faults a second). Holding the threshold at glibc's largest value and keeping the freed
heap lets the next step reuse those pages (docs/performance.md)."""
import ctypes
import ctypes.util

M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3      # glibc's mallopt parameters (malloc.h)
MMAP_THRESHOLD = 32 << 20        # glibc's largest on a 64-bit system (4 Mi x sizeof(long))
TRIM_THRESHOLD = 1 << 30         # freed heap kept before any is handed back
TOP_PAD = 256 << 20              # each heap growth asks this much more, so the next ones are rare


def keep_freed_memory():
    """Set glibc's malloc to reuse freed memory instead of returning it to the kernel; True where it
    did, False where the C library is not glibc (macOS, Windows, musl), which keeps its own rules."""
    name = ctypes.util.find_library("c")
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError, TypeError):
        return False
    return all(mallopt(param, value) == 1 for param, value in
               ((M_MMAP_THRESHOLD, MMAP_THRESHOLD), (M_TRIM_THRESHOLD, TRIM_THRESHOLD), (M_TOP_PAD, TOP_PAD)))
