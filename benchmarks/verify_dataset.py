"""Dataset verification throughput: every frame of every sequence, simulator against the integer
reference, on worker processes.

Usage: python benchmarks/verify_dataset.py [DATASET_DIR] [--workers N] [--frames N] [--sequences N]

Without DATASET_DIR the default dataset (``snnmap data generate``: 38 sequences, seed 0) is
generated into a temporary folder. The bundled demo model is compiled for generic-core as
``snnmap demo`` compiles it, then :func:`snnmap.verify_dataset.verify_dataset` runs in a fresh
subprocess, so that its figures are its own (each step runs in its own subprocess, started from
this small one: Linux carries ``ru_maxrss`` across fork and exec, so a child of a process that
had compiled would report the compile's peak): wall time (worker start-up included), frames per
second, and peak resident memory from ``resource.getrusage``: the parent's (``RUSAGE_SELF``)
and the largest worker's (``RUSAGE_CHILDREN`` reports the largest waited-for child, not a sum),
with ``parent + workers x largest worker`` as the bound on what was resident at once.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


GENERATE = "import sys; from snnmap.data import generate_dataset; generate_dataset(sys.argv[1])"  # snnmap data generate's defaults
COMPILE = """import sys
from snnmap.demo import MODEL, bundled, load_frames
from snnmap.frontends import load_graph
from snnmap.outputs import compile_to_dir
compile_to_dir(load_graph(bundled(MODEL)), "generic-core", *load_frames(), sys.argv[1])
"""


def measure(outdir: str, data: str, workers: int | None, frames: int | None, sequences: int | None) -> dict:
    """Verify in this process (a fresh one): the verdict and the figures, as a dict."""
    import resource

    from snnmap.verify_dataset import verify_dataset

    start = time.perf_counter()
    verdict = verify_dataset(outdir, data, frames=frames, sequences=sequences, workers=workers)
    seconds = time.perf_counter() - start
    mib = lambda who: resource.getrusage(who).ru_maxrss / 1024  # noqa: E731  (Linux: KiB)
    return {"line": verdict.line(), "exact": verdict.exact, "frames": verdict.steps, "sequences": verdict.sequences,
            "workers": min(workers or os.cpu_count() or 1, verdict.sequences), "seconds": seconds,
            "parent_mib": mib(resource.RUSAGE_SELF), "worker_mib": mib(resource.RUSAGE_CHILDREN)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="?", help="a dataset folder (default: generate the default dataset into a temporary folder)")
    parser.add_argument("--workers", type=int, help="worker processes (default all cores)")
    parser.add_argument("--frames", type=int, help="at most N frames per sequence (default all)")
    parser.add_argument("--sequences", type=int, help="the first N sequences (default all)")
    parser.add_argument("--measure", nargs=2, metavar=("OUTDIR", "DATA"), help=argparse.SUPPRESS)  # the child's role
    args = parser.parse_args()
    if args.measure:
        print(json.dumps(measure(*args.measure, args.workers, args.frames, args.sequences)))
        return 0

    with tempfile.TemporaryDirectory(prefix="snnmap-bench-") as tmp:
        data = args.data
        if data is None:
            data = str(Path(tmp) / "data")
            start = time.perf_counter()
            subprocess.run([sys.executable, "-c", GENERATE, data], check=True)
            print(f"generated the default dataset in {time.perf_counter() - start:.1f} s", file=sys.stderr)
        outdir = str(Path(tmp) / "demo")
        subprocess.run([sys.executable, "-c", COMPILE, outdir], check=True, stdout=subprocess.DEVNULL)
        extra = [f"--{k}={v}" for k in ("workers", "frames", "sequences") if (v := getattr(args, k)) is not None]
        child = subprocess.run([sys.executable, __file__, "--measure", outdir, data, *extra], stdout=subprocess.PIPE, text=True)
        if child.returncode != 0:
            return child.returncode
        r = json.loads(child.stdout)
    print(r["line"])
    print(f"bundled demo LidarSNN on generic-core, {r['sequences']} sequences, {r['frames']:,} frames, {r['workers']} worker{'s' if r['workers'] > 1 else ''} "
          f"({os.cpu_count()} cores): {r['seconds']:.1f} s wall, {r['frames'] / r['seconds']:.1f} frames/s; peak memory: parent "
          f"{r['parent_mib']:.0f} MiB, largest worker {r['worker_mib']:.0f} MiB, at most "
          f"{(r['parent_mib'] + r['workers'] * r['worker_mib']) / 1024:.2f} GiB resident at once  (goals < 60 s, < 2 GB)")
    return 0 if r["exact"] else 1


if __name__ == "__main__":
    sys.exit(main())
