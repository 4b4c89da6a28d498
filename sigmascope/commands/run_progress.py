"""What ``sigmascope run`` shows while its runs go: a progress bar of a fused call's
iterations (moved chunk by chunk from inside the compiled loop), a progress bar per ask/tell
seed, and on a terminal a pycma-style table of their latest iterations under the bars."""

from __future__ import annotations

import sys

from sigmascope.commands.common import console, progress_bars


def execute(plan, seeds, chosen, finished, landscape, log=None) -> None:
    """The plan's runs, with a bar of the compiled call (fused) or a bar per seed (ask/tell), and on a
    terminal a table of the ask/tell runs' latest iterations under the bars."""
    import contextlib

    from sigmascope import orchestration

    out = console()
    table = None
    with contextlib.ExitStack() as stack:
        if orchestration.fusable(landscape, plan.optimizer, chosen):
            bars = None
        elif out.is_terminal:
            from rich.console import Group
            from rich.live import Live

            bars, table = progress_bars(out), LiveTable()
            stack.enter_context(Live(Group(bars, table), console=out, refresh_per_second=8))
        else:  # logs: one line per run, no table
            bars = stack.enter_context(progress_bars(out))
        reporter = Reporter(out, bars, plan, landscape.name, table)
        try:
            orchestration.execute(plan, seeds, chosen, finished, reporter, log)
        except KeyboardInterrupt:
            if bars is not None:
                print(f"interrupted; continue with: sigmascope run --resume {plan.out}", file=sys.stderr)
            raise


class Reporter:
    """Rich's progress bar of a fused call, a progress bar per ask/tell seed (and the live
    table's rows, when there is one)."""

    def __init__(self, out, bars, plan, landscape_name: str, table=None):
        self.out, self.bars, self.plan, self.landscape_name = out, bars, plan, landscape_name
        self.table = table

    def fused(self, seeds):
        """A bar of the compiled call's iterations (all its runs advance together), which the
        call moves from inside its loop, chunk by chunk (``run_fused``'s ``progress``)."""
        import contextlib

        @contextlib.contextmanager
        def bar():
            with progress_bars(self.out) as bars:
                task = bars.add_task(f"{len(seeds)} fused run(s)", total=self.plan.iterations)
                yield lambda done, total: bars.update(task, completed=done)

        return bar()

    def seed(self, seed):
        task = self.bars.add_task(f"seed {seed}", total=self.plan.iterations)
        return lambda done, total: self.bars.update(task, completed=done)

    def watch(self, seed):
        return self.table.watch(seed) if self.table is not None else None


class LiveTable:
    """A pycma-style table under the progress bars: per seed, its latest iteration, the best
    fitness evaluated so far (candidates and means, finite values, seen by this process), the
    fitness at the mean, the expected fitness, sigma and evaluations per second (the run's
    average). Rendered by rich's Live from its refresh thread; a row is replaced whole."""

    SHOWN = 8  # rows of the latest seeds

    def __init__(self):
        self.rows: dict[int, tuple] = {}

    def watch(self, seed: int):
        import numpy as np

        best = -np.inf

        def take(iteration) -> None:
            nonlocal best
            seen = np.append(np.asarray(iteration.fitness, dtype=float), iteration.fitness_at_mean)
            seen = seen[np.isfinite(seen)]
            best = max(best, float(seen.max())) if seen.size else best
            rate = iteration.evaluations / iteration.wall_time if iteration.wall_time > 0 else float("nan")
            self.rows[seed] = (iteration.t, best, iteration.fitness_at_mean, iteration.expected_fitness,
                               iteration.sigma, rate)

        return take

    def __rich__(self):
        from rich import box
        from rich.table import Table

        table = Table(box=box.SIMPLE_HEAD, padding=(0, 1), show_edge=False)
        for heading in ("seed", "iteration", "best so far", "fitness at mean", "expected fitness", "sigma",
                        "evaluations/s"):
            table.add_column(heading, justify="right")
        for seed, (t, best, at_mean, expected, sigma, rate) in list(self.rows.items())[-self.SHOWN:]:
            table.add_row(str(seed), str(t), *(f"{value:.6g}" for value in (best, at_mean, expected, sigma)),
                          f"{rate:.4g}")
        return table
