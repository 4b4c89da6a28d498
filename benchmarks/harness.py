"""What every benchmark script shares: starting JAX the same way, peak memory, JAX's compile
time, and running one part of a benchmark in a fresh process.

A benchmark script imports this as ``harness`` (Python puts the script's own folder first on
``sys.path``). Each script's workers print one JSON line; ``run_worker`` reads it back.
"""

from __future__ import annotations

import contextlib
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@contextlib.contextmanager
def worktree(rev: str, folder: Path):
    """``rev`` checked out at ``folder`` as a detached git worktree, removed again afterwards."""
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(folder), rev], check=True,
                   capture_output=True)
    try:
        yield folder
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(folder)], check=False,
                       capture_output=True)


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far, MiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def start_jax(x64: bool, cache: str | None = None):
    """Import JAX (x64 as asked) with no on-disk cache of compiled programs, so compilation is
    always part of what is timed; or, given ``cache``, with that folder as the cache, set as the
    CLI sets its own (every program kept, however quickly it compiled)."""
    import jax

    jax.config.update("jax_enable_x64", x64)
    if cache:
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    else:
        jax.config.update("jax_enable_compilation_cache", False)
    jax.devices()  # start the CPU backend now, outside the timings
    return jax


class CompileClock:
    """Sums JAX's own compile-event durations (tracing, lowering, XLA compile) by phase.

    JAX records these only for top-level computations, so nested jits are not counted twice.
    """

    EVENTS = (
        "/jax/core/compile/jaxpr_trace_duration",
        "/jax/core/compile/jaxpr_to_mlir_module_duration",
        "/jax/core/compile/backend_compile_duration",
    )

    def __init__(self, jax):
        self.phase = None
        self.seconds: dict[str, float] = {}
        jax.monitoring.register_event_duration_secs_listener(self._record)

    def _record(self, event, duration, **_):
        if event in self.EVENTS and self.phase is not None:
            self.seconds[self.phase] = self.seconds.get(self.phase, 0.0) + duration


def run_worker(script: str, part: str, *arguments: str, python=None, timeout: float | None = None) -> dict:
    """Run ``script --worker part arguments...`` in a fresh process of ``python`` (default: this
    interpreter; a peer's virtualenv for evosax + gymnax), stopped after ``timeout`` seconds, and
    return its JSON result, with ``startup``: the process's time outside its timed ``seconds``
    (interpreter, imports, JAX's start, exit) and any ``phases`` it reports beyond them
    (``extra_phases``)."""
    command = [str(python or sys.executable), script, "--worker", part, *arguments]
    began = time.perf_counter()
    try:
        done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False, timeout=timeout)
    except subprocess.TimeoutExpired:
        sys.exit(f"the {part} worker took more than {timeout:g} s and was stopped")
    if done.returncode:
        sys.exit(f"the {part} worker failed:\n{done.stderr}")
    result = json.loads(done.stdout.splitlines()[-1])
    untimed = sum(result.get("phases", {}).get(name, 0.0) for name in result.get("extra_phases", ()))
    result["startup"] = time.perf_counter() - began - result["seconds"] - untimed
    return result


def take_turns(parts, repeats: int, run_part, note=lambda result: "") -> dict[str, list[dict]]:
    """Every part ``repeats`` times, ``run_part(part)`` each time (a fresh process), the order
    rotated between repetitions so that a noisy neighbour hurts all parts alike; prints each
    timing (and ``note(result)`` after it) as it comes."""
    runs = {part: [] for part in parts}
    width = max(map(len, parts))
    for repeat in range(repeats):
        first = repeat % len(parts)
        for part in parts[first:] + parts[:first]:
            runs[part].append(run_part(part))
            result = runs[part][-1]
            print(f"  repetition {repeat + 1}: {part:{width}s} {result['seconds']:7.2f} s{note(result)}", flush=True)
    return runs
