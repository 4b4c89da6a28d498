"""Benchmark: where the test suite's time goes, and the suite against an earlier commit's.

    .venv/bin/python benchmarks/suite_time.py [--against REV] [--top N]

Runs the suite as CI runs it (``python -m pytest`` with the repository's settings: 2 workers,
``CI=true``) on this checkout and, with ``--against``, on a clean worktree of an earlier commit
with its own two environments, made as README.md's test command makes them (their install is
not timed), one suite after the other in this run. For each it prints the wall
time, the summed time of every test's setup, call and teardown (what the two workers shared),
the share a perfect split of that work would leave (sum / 2), and the files and tests that cost
most. Target (issue 25): under 10 minutes of wall time on 2 cores. The machine should be quiet:
the suite uses both cores.
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import worktree

ROOT = Path(__file__).resolve().parent.parent
TARGET = 600.0  # s of wall time
LINE = re.compile(r"^\s*([\d.]+)s (setup|call|teardown)\s+(\S+)")
RESULT = re.compile(r"\d+ (passed|failed).* in [\d.]+s")  # pytest's last line


def run_suite(folder: Path, python: str) -> dict:
    """The suite in ``folder``, timed; its per-test durations from pytest's own report."""
    began = time.perf_counter()
    result = subprocess.run([python, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--durations=0"],
                            cwd=folder, capture_output=True, text=True, env={**os.environ, "CI": "true"}, check=False)
    wall = time.perf_counter() - began
    durations = [(float(m[1]), m[3]) for m in map(LINE.match, result.stdout.splitlines()) if m]
    summary = next((line for line in reversed(result.stdout.splitlines()) if RESULT.search(line)), "")
    return {"wall": wall, "durations": durations, "summary": summary.strip("= "), "code": result.returncode}


def install(folder: Path) -> None:
    """The earlier commit's environments: a core install and the editable one with ``dev``."""
    for venv, target in ((".venv-core", "."), (".venv", "-e.[dev]")):
        subprocess.run([sys.executable, "-m", "venv", venv], cwd=folder, check=True)
        subprocess.run([f"{venv}/bin/pip", "install", "-q", target], cwd=folder, check=True, capture_output=True)


def report(label: str, timing: dict, top: int) -> None:
    total = sum(seconds for seconds, _ in timing["durations"])
    by_file = collections.Counter()
    by_test = collections.Counter()
    for seconds, test in timing["durations"]:
        by_file[test.split("::")[0]] += seconds
        by_test[test] += seconds
    print(f"\n{label}: {timing['wall']:.0f} s wall (target {TARGET:.0f}), pytest exit {timing['code']}: "
          f"{timing['summary']}")
    print(f"  summed test time {total:.0f} s; split evenly over 2 workers {total / 2:.0f} s")
    print("  files:")
    for name, seconds in by_file.most_common(top):
        print(f"    {seconds:7.1f} s  {name}")
    print("  tests:")
    for name, seconds in by_test.most_common(top):
        print(f"    {seconds:7.1f} s  {name}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--against", help="an earlier commit to time in the same run")
    parser.add_argument("--top", type=int, default=12, help="how many files and tests to list")
    args = parser.parse_args(argv)
    timings = {}
    if args.against:
        with tempfile.TemporaryDirectory() as scratch, worktree(args.against, Path(scratch) / "earlier") as folder:
            (folder / "node_modules").symlink_to(ROOT / "node_modules")  # the browser tests' playwright-core
            install(folder)
            timings[f"{args.against} (earlier)"] = run_suite(folder, str(folder / ".venv" / "bin" / "python"))
    timings["this checkout"] = run_suite(ROOT, sys.executable)
    for label, timing in timings.items():
        report(label, timing, args.top)
    if len(timings) == 2:
        earlier, now = (t["wall"] for t in timings.values())
        print(f"\nthis checkout / earlier: {now / earlier:.2f}x the wall time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
