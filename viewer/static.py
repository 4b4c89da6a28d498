"""Static pictures of runs, for when there is no browser: PNG files drawn with matplotlib.

- ``trajectories_png``: a 2-D landscape's fitness as a heatmap, with every run's mean
  trajectory on top (one colour per configuration, seed 0 drawn boldly, other seeds faintly),
  the start as a red X as in Lehman et al. (2018), Figure 1, and each run's end as a dot.
- ``expected_vs_mean_png``: fitness at the mean against expected fitness along runs
  (Lehman et al. 2018, Figure 3).
- ``curves_png``: any per-iteration quantity, one line per run (e.g. loss - loss*).
- ``bands_png``: median and a quantile band (interquartile, or min-max) over seeds against what was spent
  (Kurenkov & Maksudov 2021, Figures 1 and 2).
- ``mass_spring_png``: a mass-spring robot's episode as a strip of instants, one row per
  controller (DiffTaichi's drawing: masses as dots, actuated springs thicker).

Each function takes what it draws from the records and landscapes here, and hands plain arrays to
a module-level builder of the figure. Inside ``drawing_in_background()`` the builders run in a
second process (``sigmascope reproduce`` draws its pictures while it scores the runs): the
function returns at once, and the file is written when the block ends. Either way a picture is
written whole or not at all (``files.write_atomically``): a Ctrl-C never leaves an empty PNG.

Viewers read run records and landscapes only; they never train.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
from collections import defaultdict
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers.records import RunRecord
from sigmascope.util.arrays import evenly_spaced, strided
from sigmascope.util.files import discard_temporaries, shared_mode, write_atomically

GRID = 400  # heatmap resolution per axis
# Drawing thousands of points per line costs seconds and shows nothing more at this size.
MAX_LINE_POINTS = 400


def trajectories_png(
    landscape: Landscape, records: Sequence[RunRecord], path: str | Path, title: str | None = None
) -> Path:
    xs, ys, fitness = landscape.grid(GRID)
    by_label: dict[str, list[RunRecord]] = defaultdict(list)
    for record in records:
        by_label[record.label].append(record)
    runs = []  # (label, seeds of the label, bold, (points, 2) path), in drawing order
    for label, group in by_label.items():
        first = min(group, key=lambda r: r.seed)
        for record in sorted(group, key=lambda r: r.seed):
            runs.append((label, len(group), record is first, strided(record.mean_trajectory, MAX_LINE_POINTS)))
    return _draw(_trajectories_figure, path, xs, ys, fitness, runs, np.asarray(landscape.start),
                 title or landscape.name)


def _trajectories_figure(xs, ys, fitness, runs, start, title):
    plt = _pyplot()
    figure, axes = plt.subplots(figsize=(7.5, 6.0), dpi=110)
    image = axes.imshow(
        fitness, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap="viridis", aspect="auto"
    )
    figure.colorbar(image, ax=axes, label="fitness (maximized)")
    colours = plt.get_cmap("tab10")
    labels = list(dict.fromkeys(label for label, _, _, _ in runs))
    for label, seeds, bold, path_xy in runs:
        colour = colours(labels.index(label) % 10)
        axes.plot(
            path_xy[:, 0],
            path_xy[:, 1],
            color=colour,
            lw=1.8 if bold else 0.6,
            alpha=1.0 if bold else 0.35,
            label=f"{label} ({seeds} seeds)" if bold else None,
        )
        # End points on top of every line: on these landscapes many runs share one axis.
        axes.plot(*path_xy[-1], "o", color=colour, ms=8 if bold else 4, mec="black", mew=0.8, zorder=5)
    axes.plot(*start, "x", color="red", ms=10, mew=2.5, label="start")
    axes.set_xlim(xs[0], xs[-1])
    axes.set_ylim(ys[0], ys[-1])
    axes.set_xlabel("x")
    axes.set_ylabel("y")
    axes.set_title(title)
    axes.legend(loc="upper left", fontsize=7, framealpha=0.85)
    return figure


def expected_vs_mean_png(
    panels: Sequence[tuple[str, RunRecord]], path: str | Path, title: str | None = None
) -> Path:
    """One panel per (title, record): fitness at the mean and expected fitness per iteration."""
    curves = [(panel_title, record.expected_fitness, record.fitness) for panel_title, record in panels]
    return _draw(_expected_vs_mean_figure, path, curves, title)


def _expected_vs_mean_figure(panels, title):
    plt = _pyplot()
    figure, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), dpi=110, squeeze=False)
    for axis, (panel_title, expected, at_mean) in zip(axes[0], panels):
        iterations = np.arange(len(at_mean))
        axis.plot(iterations, expected, label="expected fitness (population mean)")
        axis.plot(iterations, at_mean, label="fitness at the mean")
        axis.set_title(panel_title, fontsize=9)
        axis.set_xlabel("iteration")
        axis.set_ylabel("fitness")
        axis.legend(fontsize=7)
    if title:
        figure.suptitle(title)
    return figure


def curves_png(
    curves: Sequence[tuple[str, np.ndarray]],
    path: str | Path,
    ylabel: str,
    log: bool = False,
    title: str | None = None,
) -> Path:
    """One line per (label, values against iteration); one colour per label, first seed bold."""
    return _draw(_curves_figure, path, curves, ylabel, log, title)


def _curves_figure(curves, ylabel, log, title):
    plt = _pyplot()
    figure, axes = plt.subplots(figsize=(7.5, 4.8), dpi=110)
    colours = plt.get_cmap("tab10")
    labels = list(dict.fromkeys(label for label, _ in curves))
    for label, values in curves:
        first = next(v for other, v in curves if other == label) is values
        steps = np.arange(len(values))
        keep = strided(np.stack([steps, values], axis=-1), 2000)
        axes.plot(
            keep[:, 0], keep[:, 1], color=colours(labels.index(label) % 10),
            lw=1.6 if first else 0.7, alpha=1.0 if first else 0.5, label=label if first else None,
        )
    if log:
        axes.set_yscale("log")
    axes.set_xlabel("iteration")
    axes.set_ylabel(ylabel)
    if title:
        axes.set_title(title, fontsize=9)
    axes.legend(fontsize=8)
    return figure


def bands_png(
    series: Sequence[tuple[str, np.ndarray, np.ndarray]],
    path: str | Path,
    xlabel: str,
    ylabel: str,
    threshold: float | None = None,
    log: bool = False,
    title: str | None = None,
    log_x: bool = False,
    band: tuple[float, float] = (0.25, 0.75),
) -> Path:
    """Per (label, x (K,), values (seeds, K)): the median over seeds as a line and the band
    between the ``band`` quantiles: the interquartile range by default (Kurenkov & Maksudov's
    Figure 1), (0, 1) for minimum to maximum (Zhang et al.'s); and a dashed threshold. ``log``
    and ``log_x`` put the values' and the spending's axis on a log scale."""
    return _draw(_bands_figure, path, series, xlabel, ylabel, threshold, log, title, log_x, band)


def _bands_figure(series, xlabel, ylabel, threshold, log, title, log_x, band):
    plt = _pyplot()
    figure, axes = plt.subplots(figsize=(7.5, 4.8), dpi=110)
    colours = plt.get_cmap("tab10")
    band_name = {(0.25, 0.75): "IQR", (0.0, 1.0): "min-max"}.get(tuple(band), f"{band[0]:g}-{band[1]:g} quantiles")
    for index, (label, x, values) in enumerate(series):
        low, median, high = np.quantile(np.asarray(values, dtype=float), [band[0], 0.5, band[1]], axis=0)
        axes.fill_between(x, low, high, color=colours(index % 10), alpha=0.2, lw=0)
        axes.plot(x, median, color=colours(index % 10), lw=1.6, label=f"{label} (median, {band_name})")
    if threshold is not None:
        axes.axhline(threshold, color="0.3", lw=0.8, ls="--", label=f"threshold {threshold:.3g}")
    if log:
        axes.set_yscale("log")
    if log_x:
        axes.set_xscale("log")
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    if title:
        axes.set_title(title, fontsize=9)
    axes.legend(fontsize=8)
    return figure


def mass_spring_png(rows: Sequence[tuple[str, np.ndarray]], springs: np.ndarray, actuated: np.ndarray,
                    ground: float, path: str | Path, instants: int = 6) -> Path:
    """Per (label, positions (T, M, 2)): the robot at ``instants`` evenly spaced times, later
    instants darker, the head (mass 0) red, on the ground line; one row per controller."""
    return _draw(_mass_spring_figure, path, rows, springs, actuated, ground, instants)


def _mass_spring_figure(rows, springs, actuated, ground, instants):
    plt = _pyplot()
    figure, axes = plt.subplots(len(rows), 1, figsize=(9, 1.5 * len(rows) + 0.6), dpi=110, squeeze=False,
                                sharex=True, constrained_layout=True)  # one x scale: distances compare
    for axis, (label, positions) in zip(axes[:, 0], rows):
        times = evenly_spaced(len(positions), instants, distinct=False)  # always `instants` pictures
        for order, t in enumerate(times):
            shade = 0.75 - 0.65 * order / max(1, instants - 1)
            x = positions[t]
            for (a, b), active in zip(springs, actuated):
                axis.plot(x[[a, b], 0], x[[a, b], 1], color=("tab:blue" if active else str(shade)),
                          lw=1.8 if active else 0.7, alpha=1.0 if order == instants - 1 else 0.6)
            axis.scatter(x[1:, 0], x[1:, 1], s=6, color=str(shade), zorder=3)
            axis.scatter(x[:1, 0], x[:1, 1], s=12, color="tab:red", zorder=4)
        axis.plot(positions[:, 0, 0], positions[:, 0, 1], color="tab:red", lw=0.6, alpha=0.5)
        axis.axhline(ground, color="0.2", lw=1.0)
        axis.set_aspect("equal")
        axis.set_title(label, fontsize=8, loc="left")
        axis.tick_params(labelsize=7)
    axes[-1, 0].set_xlabel("x (grid units); instants from light to dark, the head in red", fontsize=8)
    return figure


# -- drawing, here or in a second process -------------------------------------------------------


class PictureError(OSError):
    """The second process of ``drawing_in_background`` failed to write a picture."""


class _Painter:
    """The second process: ``python -m sigmascope.viewer.static``, which draws each job whose
    file is named on a line of its standard input until that closes. A job goes by file, not
    down the pipe, so that handing over a large picture never waits for the drawing of the one
    before it. Started as a fresh interpreter (not forked: JAX's threads do not survive a fork,
    and multiprocessing's spawn would re-run a caller's unguarded script)."""

    def __init__(self) -> None:
        self.folder = Path(tempfile.mkdtemp(prefix="sigmascope-pictures-"))
        self.errors = open(self.folder / "stderr", "w+b")  # closed in finish
        # -P: the module is found where this process found it, never in the working folder
        # (a checkout's own sigmascope folder would shadow the installed package there).
        self.process = subprocess.Popen([sys.executable, "-P", "-m", __name__, str(self.folder)],
                                        stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self.errors)
        self.jobs = 0
        self.paths: list[Path] = []  # the pictures asked for, whose temporary files finish may remove

    def submit(self, build, path: Path, arguments) -> None:
        self.paths.append(path)
        job = self.folder / f"{self.jobs}.pickle"
        job.write_bytes(pickle.dumps((build.__name__, str(path), arguments)))
        try:
            self.process.stdin.write(f"{job}\n".encode())
            self.process.stdin.flush()
        except BrokenPipeError:  # the process has ended: say why (the CLI takes a BrokenPipeError for its own)
            raise PictureError(self._failure(self.process.wait())) from None
        self.jobs += 1

    def finish(self, completed: bool) -> None:
        """Wait for the pictures (or, when the caller failed, stop drawing them); raise
        ``PictureError`` if one failed."""
        try:
            if not completed:
                self.process.kill()
            with contextlib.suppress(BrokenPipeError):
                self.process.stdin.close()
            code = self.process.wait()
            failure = self._failure(code) if completed and code != 0 else None
            if code != 0:  # killed (or failed) mid-write, it may have left temporary files: removed here
                with contextlib.suppress(OSError):
                    for path in self.paths:
                        discard_temporaries(path)
        finally:
            self.errors.close()
            shutil.rmtree(self.folder, ignore_errors=True)
        if failure:
            raise PictureError(failure)

    def _failure(self, code: int) -> str:
        """What the process said last, as the reason it failed."""
        self.errors.seek(0)
        said = self.errors.read().decode(errors="replace").strip().splitlines()
        return f"drawing the pictures failed: {said[-1] if said else f'exit code {code}'}"


_painter: _Painter | None = None  # the second process, inside drawing_in_background()


@contextlib.contextmanager
def drawing_in_background() -> Iterator[None]:
    """Inside the block, the ``*_png`` functions hand their figure to a second process and
    return its path at once; the block ends when every file is written (``PictureError`` if one
    could not be). matplotlib holds the GIL while it draws, so a thread would not overlap
    drawing with the work that follows; a process does, on a machine with a second core. With
    one core the functions draw here, as outside the block. The process starts at once, so that
    its imports overlap whatever comes before the first picture."""
    global _painter
    if _painter is not None or _cores() < 2:
        yield
        return
    _painter = _Painter()
    completed = False
    try:
        yield
        completed = True
    finally:
        painter, _painter = _painter, None
        painter.finish(completed)


def _draw(build, path, *arguments) -> Path:
    """``build(*arguments)``'s figure saved as ``path``: now, or in the second process."""
    path = Path(path)
    if _painter is None:
        return _build_and_save(build, path, arguments)
    _painter.submit(build, path, arguments)
    return path


def _serve(folder: Path) -> None:
    """The second process's loop (see ``_Painter``). It unpickles only files in ``folder``, the
    private (0700) folder its parent made for it and named on its command line, and calls only
    this module's figure builders: a job names one, it cannot name any other function."""
    _pyplot()
    for line in sys.stdin:
        job = Path(line.strip())
        if job.parent != folder:
            raise ValueError(f"a job outside the painter's folder {folder}: {job}")
        name, path, arguments = pickle.loads(job.read_bytes())
        job.unlink()
        if not (name.startswith("_") and name.endswith("_figure")):
            raise ValueError(f"not a figure builder: {name!r}")
        _build_and_save(globals()[name], Path(path), arguments)


def _build_and_save(build, path: Path, arguments) -> Path:
    """The figure written whole or not at all (``files.write_atomically``): a Ctrl-C or a failure
    while matplotlib writes leaves no empty or half-written PNG under ``path``'s name. The bytes
    are those ``savefig(path)`` writes (the format is the name's, as savefig would infer it)."""
    figure = build(*arguments)
    try:
        form = path.suffix[1:].lower() or "png"
        write_atomically(path, lambda handle: figure.savefig(handle, format=form, bbox_inches="tight"),
                         mode=shared_mode())
    finally:
        _pyplot().close(figure)
    return path


def _pyplot():
    """matplotlib's pyplot on the Agg backend (files only: no display is needed or opened),
    imported where a figure is drawn: a process that hands its drawing to another never pays
    for the import."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _cores() -> int:
    """CPU cores this process may run on."""
    affinity = getattr(os, "sched_getaffinity", None)  # not on macOS
    return len(affinity(0)) if affinity else os.cpu_count() or 1


if __name__ == "__main__":
    _serve(Path(sys.argv[1]))
