"""The robustness report: one self-contained HTML file (plotly.js embedded, so it opens offline)
and a JSON sidecar with every number it shows; optionally every figure as PNG through kaleido.

For each landscape among the runs, the report shows:

- 2-D landscapes: the fitness as a heatmap with every run's mean trajectory and, on a slider,
  the kept populations at iteration t;
- fitness at the mean and expected fitness against iterations (Lehman et al. 2018, Figure 3);
  the expected fitness is estimated afresh (``robustness.expected``) for pure-JAX landscapes
  and is the optimizer's own population mean otherwise;
- learning curves against evaluations: median and inter-quartile range across seeds;
- the perturbed fitness of each method (violins, Figures 7/8), each run's robustness score, a
  sweep of the score against the perturbation scale, a table of the scores and the
  Mann-Whitney U / Welch tests between every pair of methods.

A plain-text summary at the top says what was run and which method was most robust, with the
p-values. Baselines (``robustness.scores``): ``"auto"`` takes Lehman's score (baseline 0)
unless a landscape's recorded fitness is never positive (a cost), where the score is taken
against each run's fitness at its start (the share of the improvement a perturbation keeps).

Seeds: every random draw of a report derives from its one ``seed``, the study's. The
perturbation studies and the comparisons' bootstrap intervals take it as ``sigmascope
robustness`` does (so the two print the same numbers), the fresh expected-fitness samples take
it as their JAX key, and the two subsamplings of the figures (populations on the slider, the
violins' points) draw from streams of it, one per figure kind and landscape
(``report_series.draws``). The same records and seed give the same report; the records are
only read.

Sizes: curves are decimated to what a screen shows (at most ``POINTS`` per run), populations
to ``FRAMES`` slider steps of at most ``POPULATION_POINTS`` points per method, perturbation
violins to ``VIOLIN_POINTS`` values per method; the JSON sidecar keeps the full per-run
results.

The numbers are a typed model (``robustness.report_model``), the figures' series come from
``robustness.report_series``, and the page is the Jinja2 template ``templates/report.html.j2``
(autoescaped: run and landscape names are the user's strings).
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import sys
import tempfile
import time
import types
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sigmascope import landscapes
from sigmascope.optimizers.records import RunRecord
from sigmascope.robustness import api, figures
from sigmascope.robustness import report_model as model
from sigmascope.robustness import report_series as series
from sigmascope.robustness import report_world as world
from sigmascope.robustness.report_model import (
    EPISODES_PER_POINT,
    FRAMES,
    GRID,
    LEVEL,
    POINTS,
    POINTS_PER_FACTOR,
    POPULATION_POINTS,
    SWEEP,
    VIOLIN_POINTS,
    Report,
    Section,
)
from sigmascope.util.extras import require
from sigmascope.util.files import shared_mode, write_text

# The report's constants stay importable from here, as they always were.
__all__ = ["FRAMES", "GRID", "LEVEL", "POINTS", "POPULATION_POINTS", "SWEEP", "VIOLIN_POINTS", "Report", "ReportError",
           "Section", "build", "export_pngs", "render_html", "write"]

TEMPLATES = Path(__file__).with_name("templates")


class ReportError(ValueError):
    """Runs that cannot make a report (none, or figures that would mean nothing)."""


def build(loaded: Sequence[tuple[str, RunRecord]], sigma: float = api.SIGMA, perturbations: int = api.PERTURBATIONS,
          repeats: int = api.REPEATS, seed: int = api.SEED, baseline=api.BASELINE, title: str | None = None,
          per_layer: bool = False, dynamics: dict | None = None, dynamics_points: int = POINTS_PER_FACTOR,
          dynamics_episodes: int = EPISODES_PER_POINT) -> Report:
    """Every number and figure of the report for ``(source, record)`` pairs; with ``dynamics``
    (factor -> (low, high), ``robustness.dynamics``) the world's robustness too, beside the
    parameters', and how the two relate."""
    if not loaded:
        raise ReportError("no run records to report on")
    by_landscape: dict[str, list[tuple[str, RunRecord]]] = defaultdict(list)
    for source, record in loaded:
        by_landscape[record.landscape["name"]].append((source, record))
    settings = model.Settings(sigma=sigma, perturbations=perturbations, repeats=repeats, seed=seed,
                              baseline=baseline, per_layer=per_layer, dynamics=dynamics,
                              dynamics_points=dynamics_points, dynamics_episodes=dynamics_episodes)
    report = Report(title=title or "sigmascope robustness report", settings=settings, sections=[], runs=[])
    for name, group in by_landscape.items():
        report.sections.append(_section(report, name, group))
    report.summary = model.summary([record for _, record in loaded], report.sections, settings)
    return report


def write(report: Report, out: Path, png_dir: Path | None = None) -> dict[str, object]:
    """Write ``out`` (HTML), ``out`` with ``.json`` (the sidecar) and, with ``png_dir``, one PNG
    per figure. Everything is made before anything is written (the PNGs in a temporary folder),
    and each file is written atomically: a failed export leaves no half-written report."""
    out = Path(out)
    model.take_claims(report, out.with_name("summary.json"))  # a reproduction's claims, when beside it
    sidecar = out.with_suffix(".json")
    out.parent.mkdir(parents=True, exist_ok=True)
    html, data = render_html(report), json.dumps(report.data, indent=1, default=_jsonable)
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=".report-") as staging:
        pngs = export_pngs(report, Path(staging)) if png_dir is not None else []
        write_text(out, html)
        write_text(sidecar, data)
        moved = []
        if png_dir is not None:
            Path(png_dir).mkdir(parents=True, exist_ok=True)
            for png in pngs:
                os.chmod(png, shared_mode())
                moved.append(Path(png_dir) / png.name)
                os.replace(png, moved[-1])  # a rename: each picture whole or not at all
    return {"html": out, "json": sidecar, "pngs": moved, "bytes": out.stat().st_size}


def render_html(report: Report) -> str:
    """The whole page: plotly.js inline, one div per figure, the tables and the summary."""
    import plotly.io as pio
    from markupsafe import Markup
    from plotly.offline import get_plotlyjs

    # Markup: plotly's own code and divs, which the template must not escape (everything else it does).
    divs = {figure_id: Markup(pio.to_html(report.figures[figure_id], include_plotlyjs=False, full_html=False,
                                          div_id=figure_id, validate=False, auto_play=False,
                                          config={"responsive": True, "displaylogo": False}))
            for section in report.sections for figure_id in section.figure_ids}
    return _template().render(report=report, figure_divs=divs, plotly_js=Markup(get_plotlyjs()),
                              written=time.strftime("%Y-%m-%d %H:%M"))


def export_pngs(report: Report, folder: Path) -> list[Path]:
    """Every figure as a PNG through kaleido, which drives a Chromium (Debian's ``chromium``;
    ``BROWSER_PATH`` points kaleido at another one)."""
    require("png")
    import plotly.io as pio

    if "BROWSER_PATH" not in os.environ:
        found = shutil.which("chromium") or shutil.which("chromium-browser")
        if found:
            os.environ["BROWSER_PATH"] = found
    ids = [figure_id for section in report.sections for figure_id in section.figure_ids]
    paths = [folder / f"{figure_id}.png" for figure_id in ids]
    try:
        pio.write_images([_static(report.figures[i]) for i in ids], paths, format="png", width=1000, validate=False)
    except Exception as error:  # noqa: BLE001 (kaleido raises many kinds, and none names the remedy)
        raise ReportError(
            f"PNG export through kaleido failed ({type(error).__name__}: {error}); it needs a Chromium: "
            "install Debian's chromium package, or set BROWSER_PATH to a Chromium executable"
        ) from None
    return paths


# -- one landscape -----------------------------------------------------------------------------


def _section(report: Report, name: str, group: list[tuple[str, RunRecord]]) -> Section:
    """One landscape's studies, statistics and figures (added to ``report.figures``)."""
    settings = report.settings
    try:  # the 2-D map and expected curves; studies restore each run's own
        landscape = landscapes.for_record(group[0][1])
    except (landscapes.LandscapeError, landscapes.UnknownNameError) as error:  # of many records: which one
        raise landscapes.LandscapeError(f"{group[0][0]}: {error}") from None
    labels = list(dict.fromkeys(record.label for _, record in group))
    colours = {label: figures.colour(i) for i, label in enumerate(labels)}
    baseline = model.choose_baseline(settings.baseline, [record for _, record in group])
    studies = model.study(group, settings, baseline)
    section = model.section(name, studies, settings, baseline)
    report.runs.extend(s.entry for s in studies.at(settings.sigma))
    slug = "".join(c if c.isalnum() else "-" for c in name)  # figure ids: safe in HTML ids and file names

    def add(kind: str, figure: dict) -> None:
        section.figure_ids.append(f"{kind}-{slug}")
        report.figures[section.figure_ids[-1]] = figure

    if landscape.dimension == 2 and landscape.box is not None:
        xs, ys, z = landscape.grid(GRID)
        populations = series.populations(group, labels, colours,
                                         series.draws(settings.seed, series.POPULATION_DRAWS, name))
        add("landscape", figures.landscape_map(name, {"x": xs, "y": ys, "z": z, "box": landscape.box},
                                               series.trajectories(group, colours), populations))
    curves = series.fitness_curves(group, labels, colours, landscape, settings.seed)
    section.curves = [{k: v for k, v in c.items() if k != "colour"} for c in curves]
    add("curves", figures.fitness_curves(name, curves))
    add("evaluations", figures.learning_curves(name, series.learning_curves(group, labels, colours)))
    violins = series.violins(studies, settings, labels, colours, series.draws(settings.seed, series.VIOLIN_DRAWS, name))
    add("perturbations", figures.perturbation_violins(name, violins, settings.sigma))
    add("scores", figures.score_boxes(name, [{"label": m.label, "colour": colours[m.label], "scores": m.scores}
                                             for m in section.methods]))
    add("sweep", figures.sigma_sweep(name, series.sweep(studies, settings, labels, colours)))
    if settings.dynamics:
        section.world = world.world_part(group, [s.entry for s in studies.at(settings.sigma)], settings.dynamics,
                                         settings.dynamics_points, settings.dynamics_episodes, settings.seed,
                                         baseline, LEVEL)
        add("robustness-kinds", figures.score_scatter(name, section.world.pairs, colours, section.world.correlation))
        for factor, curves in world.sweep_curves(section.world, labels, colours).items():
            add(f"world-{factor}", figures.factor_sweep(name, factor, curves))
    return section


@functools.cache
def _template():
    import jinja2

    environment = jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), autoescape=True,
                                     undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    environment.filters.update(number=_number, span=_span, p_value=model.p_value)
    return environment.get_template("report.html.j2")


def _number(value, digits: int = 4) -> str:
    return "n/a" if value is None else f"{value:.{digits}g}"


def _span(values, joiner: str) -> str:
    """An interval or quartile pair, e.g. ``0.1 - 0.3``."""
    return "n/a" if values is None else joiner.join(_number(v) for v in values)


def _static(figure: dict) -> dict:
    """A figure for a PNG: no slider or frames (a picture cannot move)."""
    layout = {k: v for k, v in figure["layout"].items() if k != "sliders"}
    return {"data": figure["data"], "layout": layout}


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot write {type(value).__name__} to JSON")


# -- the whole report from Python: robustness.report(records, "report.html") -------------------


class _Callable(types.ModuleType):
    """This module, callable: ``robustness.report(records, "report.html")`` writes what
    ``sigmascope report`` writes, while ``robustness.report.build`` and ``write`` stay what they are."""

    def __call__(self, records, out, sigma: float = api.SIGMA, perturbations: int = api.PERTURBATIONS,
                 repeats: int = api.REPEATS, seed: int = api.SEED, baseline=api.BASELINE, title: str | None = None,
                 per_layer: bool = False, dynamics=None, points: int = POINTS_PER_FACTOR,
                 episodes: int = EPISODES_PER_POINT, png: Path | None = None) -> api.Written:
        """``sigmascope report``: ``out`` (HTML) and its ``.json`` sidecar (and with ``png`` a
        folder, every figure as PNG) of ``records`` (``robustness.records_of``: records, paths or
        folders), with the command's defaults; the settings are ``robustness.study``'s. The path
        is checked before the studies run."""
        out = Path(out)
        if out.suffix.lower() not in (".html", ".htm") or out.is_dir():
            raise ReportError(f"the report must be an .html file, got {out}")
        if out.with_suffix(".json").is_dir():
            raise ReportError(f"{out.with_suffix('.json')}, where the report's numbers go, is a folder")
        api.check(sigma, perturbations, repeats)
        dynamics = api.factors(dynamics)
        built = build(api.records_of(records), sigma=sigma, perturbations=perturbations, repeats=repeats, seed=seed,
                      baseline=baseline, title=title, per_layer=per_layer, dynamics=dynamics,
                      dynamics_points=points, dynamics_episodes=episodes)
        return api.Written(built, write(built, out, png))


sys.modules[__name__].__class__ = _Callable
