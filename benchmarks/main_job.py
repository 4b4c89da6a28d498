"""Benchmark: the main job, ``sigmascope reproduce lehman2018``, end to end, as a user runs it.

    .venv/bin/python benchmarks/main_job.py [--rev REV] [--against REV] [--repeats N]

Each commit named (``--rev``, default HEAD, and ``--against``, an earlier one) is checked out in a
worktree of its own and installed as README.md's first command installs it: a fresh virtualenv
with the core install, ``pip install .`` (not timed). Then, taking turns between the commits,
each repetition runs the command in a fresh process:

- cold: with an empty compile cache (``SIGMASCOPE_CACHE_DIR`` a new folder), as on a first run;
- warm: with a cache that one earlier run of the same commit filled, as on every later run.

It prints the wall time (process start to exit) and the command's own "done in", medians and
each repetition, the stage lines' times (the command prints a line per stage when its output is
not a terminal), and the ratios between the commits. Targets (issue 25): at most 8 s cold and 5 s
warm on 2 cores. The two commits must write the same summary.json and report numbers (within
1e-12 relative: one compiled program's last bits may move when another is split off), else the
script fails. The machine should be quiet: the command uses both cores.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import worktree

TARGETS = {"cold": 8.0, "warm": 5.0}  # s of wall time
STAGE = re.compile(r"^\s*\[\s*([\d.]+) s\] (.+)$")
DONE = re.compile(r"^done in ([\d.]+) s$")


def install(folder: Path) -> Path:
    """A core install in the checkout ``folder``; its ``sigmascope``."""
    subprocess.run([sys.executable, "-m", "venv", str(folder / ".venv")], check=True)
    subprocess.run([str(folder / ".venv/bin/pip"), "install", "-q", "."], cwd=folder, check=True,
                   capture_output=True)
    return folder / ".venv/bin/sigmascope"


def run_once(command: Path, cache: Path, out: Path) -> dict:
    """One ``reproduce lehman2018`` in a fresh process: wall time, "done in" and the stages."""
    began = time.perf_counter()
    result = subprocess.run([str(command), "reproduce", "lehman2018", "--out", str(out)], capture_output=True,
                            text=True, env={**os.environ, "SIGMASCOPE_CACHE_DIR": str(cache)}, check=False)
    wall = time.perf_counter() - began
    if result.returncode != 0:
        raise SystemExit(f"{command} failed ({result.returncode}):\n{result.stderr[-2000:]}")
    lines = result.stdout.splitlines()
    stages = [(float(m[1]), m[2]) for m in map(STAGE.match, lines) if m]
    done = next(float(m[1]) for m in map(DONE.match, lines) if m)
    return {"wall": wall, "done": done, "stages": stages + [(done, "end")]}


def stage_times(result: dict) -> dict[str, float]:
    """Seconds from each stage line to the next."""
    stages = result["stages"]
    return {name: later - at for (at, name), (later, _) in zip(stages, stages[1:])}


def numbers(folder: Path) -> dict:
    """What must not change: the summary and the report's data (paths made relative)."""
    report = json.loads((folder / "report.json").read_text().replace(str(folder), "OUT"))
    return {"summary": json.loads((folder / "summary.json").read_text()), "report": report}


def same(a, b, where: str = "") -> list[str]:
    """Where a and b differ beyond 1e-12 relative (floats) or at all (anything else)."""
    if isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys():
        return [d for k in a for d in same(a[k], b[k], f"{where}/{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in same(x, y, f"{where}[{i}]")]
    if isinstance(a, float) and isinstance(b, float):
        return [] if abs(a - b) <= 1e-12 * max(abs(a), abs(b)) else [where]
    return [] if a == b else [where]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rev", default="HEAD", help="the commit to time (default HEAD)")
    parser.add_argument("--against", help="an earlier commit to time beside it")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    revs = [args.rev] + ([args.against] if args.against else [])
    with tempfile.TemporaryDirectory() as scratch_name, contextlib.ExitStack() as checkouts:
        scratch = Path(scratch_name)
        commands = {rev: install(checkouts.enter_context(worktree(rev, scratch / rev.replace("/", "-"))))
                    for rev in revs}
        results = {(rev, kind): [] for rev in revs for kind in TARGETS}
        warm = {rev: scratch / f"cache-{i}" for i, rev in enumerate(revs)}
        outs = {}
        for rev in revs:  # fill each warm cache once
            outs[rev] = scratch / f"out-{len(outs)}"
            run_once(commands[rev], warm[rev], outs[rev])
        for repeat in range(args.repeats):
            for rev in revs if repeat % 2 == 0 else revs[::-1]:
                cold = scratch / f"cold-{rev}-{repeat}"
                results[rev, "cold"].append(run_once(commands[rev], cold, scratch / f"o-{repeat}"))
                results[rev, "warm"].append(run_once(commands[rev], warm[rev], scratch / f"o-{repeat}"))
        report(revs, results)
        if len(revs) == 2:
            differ = same(*(numbers(outs[rev]) for rev in revs))
            print(f"\noutputs: {'the same' if not differ else f'{len(differ)} numbers differ, e.g. {differ[:5]}'}")
            if differ:
                return 1
    return 0


def report(revs: list[str], results: dict) -> None:
    for kind, target in TARGETS.items():
        print(f"\n{kind} (target {target:.0f} s of wall time), medians of {len(results[revs[0], kind])}:")
        for rev in revs:
            runs = results[rev, kind]
            walls = [r["wall"] for r in runs]
            wall = statistics.median(walls)
            print(f"  {rev:>12}: wall {wall:5.2f} s ({', '.join(f'{w:.2f}' for w in walls)}), "
                  f"done in {statistics.median(r['done'] for r in runs):5.2f} s, "
                  f"{'met' if wall <= target else 'not met'}")
            names = list(stage_times(runs[0]))
            start = statistics.median(r["wall"] - r["done"] for r in runs)
            print(f"      start and exit {start:.2f}; stages: " + ", ".join(
                f"{name} {statistics.median(stage_times(r).get(name, 0.0) for r in runs):.2f}" for name in names))
        if len(revs) == 2:
            now, earlier = (statistics.median(r["wall"] for r in results[rev, kind]) for rev in revs)
            print(f"  {revs[0]} / {revs[1]}: {now / earlier:.2f}x the wall time")


if __name__ == "__main__":
    sys.exit(main())
