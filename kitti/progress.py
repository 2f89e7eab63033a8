"""A dependency-free progress bar on stderr (the kitti package stays numpy + OpenCV only)."""
import sys
import time


def progress_bar(items, label, stream=sys.stderr):
    items = list(items)
    start = time.perf_counter()
    for k, item in enumerate(items, 1):
        yield item
        elapsed = time.perf_counter() - start
        done = int(30 * k / len(items))
        stream.write(f"\r{label} [{'#' * done}{'.' * (30 - done)}] {k}/{len(items)} {elapsed:.1f}s")
        stream.flush()
    stream.write("\n")
