"""Benchmark: how long the quick commands take, each in a fresh process.

    .venv/bin/python benchmarks/quick_commands.py [--repeats N]

``sigmascope --help``, ``sigmascope list`` and ``sigmascope inspect RECORD`` (a 2-D run record
made beforehand), each started ``--repeats`` times as a user starts it (the console script),
beside the two imports they no longer make: ``import jax`` and ``import
sigmascope.optimizers.es`` (the first algorithm ``list`` used to import). Target: each command
under 0.5 s (median). The order is rotated between repetitions, so a noisy neighbour hurts
all alike.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET = 0.5  # s, each quick command's median


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    command = str(Path(sys.executable).parent / "sigmascope")
    with tempfile.TemporaryDirectory() as folder:
        subprocess.run([command, "run", "--landscape", "donut", "--optimizer", "es", "--iterations", "5",
                        "--out", folder], check=True, capture_output=True)
        record = str(next(Path(folder).glob("*.run.npz")))
        parts = {
            "sigmascope --help": [command, "--help"],
            "sigmascope list": [command, "list"],
            "sigmascope inspect": [command, "inspect", record],
            "python -c 'import jax'": [sys.executable, "-c", "import jax"],
            "import sigmascope.optimizers.es": [sys.executable, "-c", "import sigmascope.optimizers.es"],
        }
        names = list(parts)
        seconds = {name: [] for name in names}
        for repeat in range(args.repeats):
            first = repeat % len(names)
            for name in names[first:] + names[:first]:
                began = time.perf_counter()
                subprocess.run(parts[name], check=True, capture_output=True)
                seconds[name].append(time.perf_counter() - began)
    print(f"medians of {args.repeats} fresh processes:")
    for name in names:
        median = statistics.median(seconds[name])
        verdict = f"  (target < {TARGET:g} s: {'met' if median < TARGET else 'NOT met'})" if name.startswith(
            "sigmascope ") else ""
        print(f"  {name:34s} {median:6.3f} s   min {min(seconds[name]):.3f}  max {max(seconds[name]):.3f}{verdict}")


if __name__ == "__main__":
    main()
