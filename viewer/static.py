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

Viewers read run records and landscapes only; they never train.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display needed, none is opened
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sigmascope.arrays import evenly_spaced, strided
from sigmascope.landscapes.base import Landscape  # noqa: E402
from sigmascope.optimizers.records import RunRecord  # noqa: E402

GRID = 400  # heatmap resolution per axis
# Drawing thousands of points per line costs seconds and shows nothing more at this size.
MAX_LINE_POINTS = 400


def trajectories_png(
    landscape: Landscape, records: Sequence[RunRecord], path: str | Path, title: str | None = None
) -> Path:
    xs, ys, fitness = landscape.grid(GRID)
    figure, axes = plt.subplots(figsize=(7.5, 6.0), dpi=110)
    image = axes.imshow(
        fitness, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap="viridis", aspect="auto"
    )
    figure.colorbar(image, ax=axes, label="fitness (maximized)")
    by_label: dict[str, list[RunRecord]] = defaultdict(list)
    for record in records:
        by_label[record.label].append(record)
    colours = plt.get_cmap("tab10")
    for index, (label, group) in enumerate(by_label.items()):
        colour = colours(index % 10)
        for record in sorted(group, key=lambda r: r.seed):
            path_xy = strided(record.mean_trajectory, MAX_LINE_POINTS)
            bold = record is min(group, key=lambda r: r.seed)
            axes.plot(
                path_xy[:, 0],
                path_xy[:, 1],
                color=colour,
                lw=1.8 if bold else 0.6,
                alpha=1.0 if bold else 0.35,
                label=f"{label} ({len(group)} seeds)" if bold else None,
            )
            # End points on top of every line: on these landscapes many runs share one axis.
            axes.plot(*path_xy[-1], "o", color=colour, ms=8 if bold else 4, mec="black", mew=0.8, zorder=5)
    start = np.asarray(landscape.start)
    axes.plot(*start, "x", color="red", ms=10, mew=2.5, label="start")
    axes.set_xlim(xs[0], xs[-1])
    axes.set_ylim(ys[0], ys[-1])
    axes.set_xlabel("x")
    axes.set_ylabel("y")
    axes.set_title(title or landscape.name)
    axes.legend(loc="upper left", fontsize=7, framealpha=0.85)
    return _save(figure, path)


def expected_vs_mean_png(
    panels: Sequence[tuple[str, RunRecord]], path: str | Path, title: str | None = None
) -> Path:
    """One panel per (title, record): fitness at the mean and expected fitness per iteration."""
    figure, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), dpi=110, squeeze=False)
    for axis, (panel_title, record) in zip(axes[0], panels):
        iterations = np.arange(record.iterations)
        axis.plot(iterations, record.expected_fitness, label="expected fitness (population mean)")
        axis.plot(iterations, record.fitness, label="fitness at the mean")
        axis.set_title(panel_title, fontsize=9)
        axis.set_xlabel("iteration")
        axis.set_ylabel("fitness")
        axis.legend(fontsize=7)
    if title:
        figure.suptitle(title)
    return _save(figure, path)


def curves_png(
    curves: Sequence[tuple[str, np.ndarray]],
    path: str | Path,
    ylabel: str,
    log: bool = False,
    title: str | None = None,
) -> Path:
    """One line per (label, values against iteration); one colour per label, first seed bold."""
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
    return _save(figure, path)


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
    return _save(figure, path)


def mass_spring_png(rows: Sequence[tuple[str, np.ndarray]], springs: np.ndarray, actuated: np.ndarray,
                    ground: float, path: str | Path, instants: int = 6) -> Path:
    """Per (label, positions (T, M, 2)): the robot at ``instants`` evenly spaced times, later
    instants darker, the head (mass 0) red, on the ground line; one row per controller."""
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
    return _save(figure, path)


def _save(figure, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, bbox_inches="tight")
    plt.close(figure)
    return path
