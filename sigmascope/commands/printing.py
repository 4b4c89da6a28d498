"""Printing for people, which the commands share: a parameter vector, a share, rich's console
and progress bars (rich is imported when one is made)."""

from __future__ import annotations


def point(values) -> str:
    """A parameter vector for humans: all of a 2-D point, a summary of a policy's weights."""
    import numpy as np

    values = np.asarray(values, dtype=float)
    if values.size <= 4:
        return "(" + ", ".join(f"{v:.4f}" for v in values) + ")"
    shown = ", ".join(f"{v:.4f}" for v in values[:3])
    return f"({shown}, ... {values.size} values, norm {np.linalg.norm(values):.4f})"


def share(value) -> str:
    return "undefined" if value is None else f"{100 * value:.1f} %"


def console():
    from rich.console import Console

    return Console(highlight=False)


def progress_bars(console):
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(
        TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
        TimeRemainingColumn(), console=console,
    )
