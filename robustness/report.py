"""The robustness report: one self-contained HTML file (plotly.js embedded, so it opens offline)
and a JSON sidecar with every number it shows; optionally every figure as PNG through kaleido.

For each landscape among the runs, the report shows:

- 2-D landscapes: the fitness as a heatmap with every run's mean trajectory and, on a slider,
  the kept populations at iteration t;
- fitness at the mean and expected fitness against iterations (Lehman 2018, Figure 3); the
  expected fitness is estimated afresh (``robustness.expected``) for pure-JAX landscapes and
  is the optimizer's own population mean otherwise;
- learning curves against evaluations: median and inter-quartile range across seeds;
- the perturbed fitness of each method (violins, Figures 7/8), each run's robustness score, a
  sweep of the score against the perturbation scale, a table of the scores and the
  Mann-Whitney U / Welch tests between every pair of methods.

A plain-text summary at the top says what was run and which method was most robust, with the
p-values. Baselines (``robustness.scores``): ``"auto"`` takes Lehman's score (baseline 0)
unless a landscape's recorded fitness is never positive (a cost), where the score is taken
against each run's fitness at its start (the share of the improvement a perturbation keeps).

Sizes: curves are decimated to what a screen shows (at most ``POINTS`` per run), populations
to ``FRAMES`` slider steps of at most ``POPULATION_POINTS`` points per method, perturbation
violins to ``VIOLIN_POINTS`` values per method; the JSON sidecar keeps the full per-run
results.
"""

from __future__ import annotations

import html
import json
import os
import shutil
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from sigmascope import landscapes
from sigmascope.extras import require
from sigmascope.files import shared_mode, write_text
from sigmascope.optimizers.records import RunRecord
from sigmascope.robustness import figures
from sigmascope.robustness import runs as robust
from sigmascope.robustness.expected import expected_fitness_along

POINTS = 400
FRAMES = 30
POPULATION_POINTS = 600
VIOLIN_POINTS = 2000
GRID = 150
SWEEP = (0.25, 0.5, 1.0, 2.0, 4.0)  # multiples of sigma (each with the study's perturbations)
LEVEL = 0.05  # significance level of the summary's verdicts


class ReportError(ValueError):
    """Runs that cannot make a report (none, or figures that would mean nothing)."""


@dataclass
class Report:
    title: str
    summary: list[str]
    sections: list[dict]  # per landscape: name, figure ids, methods, comparisons, verdict
    figures: dict[str, dict] = field(default_factory=dict)  # id -> plotly figure dictionary
    data: dict = field(default_factory=dict)  # the JSON sidecar


def build(loaded: Sequence[tuple[str, RunRecord]], sigma: float = 0.05, perturbations: int = 1000,
          repeats: int = 1, seed: int = 0, baseline="auto", title: str | None = None,
          per_layer: bool = False) -> Report:
    """Every number and figure of the report for ``(source, record)`` pairs."""
    if not loaded:
        raise ReportError("no run records to report on")
    by_landscape: dict[str, list[tuple[str, RunRecord]]] = defaultdict(list)
    for source, record in loaded:
        by_landscape[record.landscape["name"]].append((source, record))
    settings = {"sigma": sigma, "perturbations": perturbations, "repeats": repeats, "seed": seed,
                "baseline": baseline, "sweep_sigmas": [sigma * k for k in SWEEP],
                "scale": "per-layer" if per_layer else "isotropic"}
    report = Report(title=title or "sigmascope robustness report", summary=[], sections=[])
    runs_data = []
    for name, group in by_landscape.items():
        section, entries = _section(report, name, group, settings)
        report.sections.append(section)
        runs_data.extend(entries)
    report.summary = _summary(loaded, report.sections, settings)
    report.data = {
        "title": report.title,
        "summary": report.summary,
        "settings": settings,
        "runs": runs_data,
        "landscapes": [{k: v for k, v in s.items() if k != "figure_ids"} for s in report.sections],
    }
    return report


def write(report: Report, out: Path, png_dir: Path | None = None) -> dict[str, object]:
    """Write ``out`` (HTML), ``out`` with ``.json`` (the sidecar) and, with ``png_dir``, one PNG
    per figure. Everything is made before anything is written (the PNGs in a temporary folder),
    and each file is written atomically: a failed export leaves no half-written report."""
    out = Path(out)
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
    from plotly.offline import get_plotlyjs

    parts = [
        "<!doctype html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(report.title)}</title>", f"<style>{_STYLE}</style>",
        f'<script type="text/javascript">{get_plotlyjs()}</script>', "</head><body>",
        f"<h1>{html.escape(report.title)}</h1>",
        '<section id="summary"><h2>Summary</h2><pre class="summary">'
        + html.escape("\n".join(report.summary)) + "</pre></section>",
    ]
    for section in report.sections:
        parts.append(f'<section class="landscape" id="section-{html.escape(section["landscape"])}">')
        parts.append(f"<h2>{html.escape(section['landscape'])}</h2>")
        for figure_id in section["figure_ids"]:
            parts.append(pio.to_html(report.figures[figure_id], include_plotlyjs=False, full_html=False,
                                     div_id=figure_id, validate=False, auto_play=False,
                                     config={"responsive": True, "displaylogo": False}))
        parts.append(_methods_table(section))
        parts.append(_comparisons_table(section))
        parts.append("</section>")
    parts.append(f'<footer>written by sigmascope on {time.strftime("%Y-%m-%d %H:%M")}; '
                 "every number shown is in the JSON file beside this one</footer></body></html>")
    return "\n".join(parts)


def export_pngs(report: Report, folder: Path) -> list[Path]:
    """Every figure as a PNG through kaleido, which drives a Chromium (Debian's ``chromium``;
    ``BROWSER_PATH`` points kaleido at another one)."""
    require("png")
    import plotly.io as pio

    if "BROWSER_PATH" not in os.environ:
        found = shutil.which("chromium") or shutil.which("chromium-browser")
        if found:
            os.environ["BROWSER_PATH"] = found
    ids = [figure_id for section in report.sections for figure_id in section["figure_ids"]]
    paths = [folder / f"{figure_id}.png" for figure_id in ids]
    try:
        pio.write_images([_static(report.figures[i]) for i in ids], paths, format="png", width=1000, validate=False)
    except Exception as error:  # kaleido's errors name no remedy
        raise ReportError(
            f"PNG export through kaleido failed ({type(error).__name__}: {error}); it needs a Chromium: "
            "install Debian's chromium package, or set BROWSER_PATH to a Chromium executable"
        ) from None
    return paths


# -- one landscape -----------------------------------------------------------------------------


def _section(report: Report, name: str, group: list[tuple[str, RunRecord]], settings: dict):
    landscape = landscapes.for_record(group[0][1])  # the 2-D map and expected curves; studies restore each run's own
    labels = list(dict.fromkeys(record.label for _, record in group))
    colours = {label: figures.colour(i) for i, label in enumerate(labels)}
    baseline = _baseline(settings["baseline"], [record for _, record in group])
    # The study at sigma and the sweep's studies, every run at once.
    sigmas = [settings["sigma"], *settings["sweep_sigmas"]]
    studied = robust.study_runs(group, sigmas, settings["perturbations"], settings["repeats"], settings["seed"],
                                baseline, settings["scale"] == "per-layer")
    entries = [per_sigma[0][0] for per_sigma in studied]
    perturbed = {source: per_sigma[0][1] for (source, _), per_sigma in zip(group, studied)}
    rows = robust.methods(entries)
    comparison_rows = robust.comparisons(rows, seed=settings["seed"])
    verdict = robust.most_robust(rows, comparison_rows, LEVEL)[0]
    slug = "".join(c if c.isalnum() else "-" for c in name)
    ids = []

    def add(kind: str, figure: dict) -> None:
        ids.append(f"{kind}-{slug}")
        report.figures[ids[-1]] = figure

    if landscape.dimension == 2 and landscape.box is not None:
        xs, ys, z = landscape.grid(GRID)
        trajectories = []
        for _, record in group:
            path = _decimate(record.mean_trajectory, POINTS)
            trajectories.append({"label": record.label, "seed": record.seed, "colour": colours[record.label],
                                 "x": path[:, 0], "y": path[:, 1]})
        add("landscape", figures.landscape_map(name, {"x": xs, "y": ys, "z": z, "box": landscape.box}, trajectories,
                                               _populations(group, labels, colours)))
    curves = _fitness_curves(group, labels, colours, landscape, settings["seed"])
    add("curves", figures.fitness_curves(name, curves))
    add("evaluations", figures.learning_curves(name, _learning_curves(group, labels, colours)))
    violins = []
    rng = np.random.default_rng(settings["seed"])
    for label in labels:
        pooled = np.concatenate([perturbed[s] for s, r in group if r.label == label])
        if pooled.size > VIOLIN_POINTS:
            pooled = rng.choice(pooled, VIOLIN_POINTS, replace=False)
        violins.append({"label": label, "colour": colours[label], "perturbed": pooled,
                        "unperturbed": [e["unperturbed"] for e in entries if e["label"] == label]})
    add("perturbations", figures.perturbation_violins(name, violins, settings["sigma"]))
    add("scores", figures.score_boxes(name, [{"label": r["label"], "colour": colours[r["label"]], "scores": r["scores"]}
                                             for r in rows]))
    add("sweep", figures.sigma_sweep(name, _sweep(group, studied, labels, colours, settings)))
    section = {
        "landscape": name,
        "runs": len(group),
        "baseline": "zero (Lehman)" if baseline is None else baseline,
        "methods": rows,
        "comparisons": comparison_rows,
        "verdict": verdict,
        "curves": [{k: v for k, v in c.items() if k != "colour"} for c in curves],
        "figure_ids": ids,
    }
    return section, entries


def _baseline(choice, records: list[RunRecord]):
    if choice in (None, "zero"):
        return None
    if choice != "auto":
        return choice
    never_positive = all(np.nanmax(np.append(r.fitness, r.final_fitness)) <= 0 for r in records)
    return "start" if never_positive else None


def _decimate(values: np.ndarray, points: int) -> np.ndarray:
    """At most ``points`` rows, evenly spread, first and last kept."""
    if len(values) <= points:
        return np.asarray(values)
    return np.asarray(values)[np.unique(np.linspace(0, len(values) - 1, points).round().astype(int))]


def _populations(group, labels, colours) -> dict | None:
    having = [(source, record) for source, record in group if record.has_population]
    if not having:
        return None
    kept = sorted(set().union(*(set(r.population_iterations.tolist()) for _, r in having)))
    iterations = [int(kept[i]) for i in np.unique(np.linspace(0, len(kept) - 1, min(FRAMES, len(kept))).round().astype(int))]
    rng = np.random.default_rng(0)
    result = []
    for label in labels:
        records = [r for _, r in having if r.label == label]
        if not records:
            continue
        frames = []
        for iteration in iterations:
            points = [r.population[list(r.population_iterations).index(iteration)]
                      for r in records if iteration in r.population_iterations]
            points = np.concatenate(points) if points else np.zeros((0, 2))
            if len(points) > POPULATION_POINTS:
                points = points[rng.choice(len(points), POPULATION_POINTS, replace=False)]
            frames.append({"x": points[:, 0], "y": points[:, 1]})
        result.append({"label": label, "colour": colours[label], "frames": frames})
    return {"iterations": iterations, "groups": result}


def _fitness_curves(group, labels, colours, landscape, seed) -> list[dict]:
    curves = []
    for label in labels:
        records = [r for _, r in group if r.label == label]
        traces = []
        for record in records:
            if landscape.pure_jax:
                traces.append(expected_fitness_along(record, landscape, seed=seed, points=POINTS // 2))
            else:
                index = np.unique(np.linspace(0, record.iterations - 1, min(POINTS // 2, record.iterations)).round().astype(int))
                traces.append({"iterations": index.tolist(), "fitness_at_mean": record.fitness[index].tolist(),
                               "expected_fitness": record.expected_fitness[index].tolist()})
        grid = np.asarray(traces[0]["iterations"], dtype=float)

        def median(key):
            if any(t[key] is None for t in traces):
                return None
            return np.median([np.interp(grid, t["iterations"], t[key]) for t in traces], axis=0).tolist()

        curves.append({"label": label, "colour": colours[label], "iterations": grid.tolist(),
                       "fitness_at_mean": median("fitness_at_mean"), "expected_fitness": median("expected_fitness"),
                       "expected_source": "fresh samples" if landscape.pure_jax else "the optimizer's population"})
    return curves


def _learning_curves(group, labels, colours) -> list[dict]:
    curves = []
    for label in labels:
        records = [r for _, r in group if r.label == label]
        grid = _decimate(np.asarray(records[0].evaluations, dtype=float), POINTS)
        values = np.array([np.interp(grid, r.evaluations, r.fitness) for r in records])
        q25, median, q75 = np.quantile(values, [0.25, 0.5, 0.75], axis=0)
        curves.append({"label": label, "colour": colours[label], "evaluations": grid, "median": median,
                       "q25": q25, "q75": q75})
    return curves


def _sweep(group, studied, labels, colours, settings) -> list[dict]:
    sigmas = settings["sweep_sigmas"]
    curves = []
    for label in labels:
        medians = []
        for k in range(len(sigmas)):
            scores = [per_sigma[k + 1][0]["score"] for (_, r), per_sigma in zip(group, studied) if r.label == label]
            defined = [v for v in scores if v is not None]
            medians.append(float(np.median(defined)) if defined else None)
        curves.append({"label": label, "colour": colours[label], "sigmas": sigmas, "median_scores": medians})
    return curves


# -- text ----------------------------------------------------------------------------------------


def _summary(loaded, sections, settings) -> list[str]:
    records = [record for _, record in loaded]
    iterations = sorted({r.iterations for r in records})
    seeds = sorted({r.seed for r in records})
    lines = [
        f"{len(records)} run records on {len(sections)} landscape(s): "
        + ", ".join(f"{s['landscape']} ({s['runs']} runs, {len(s['methods'])} methods)" for s in sections) + ".",
        f"Iterations: {', '.join(map(str, iterations))}; seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} distinct).",
        f"Robustness: each run's final mean perturbed {settings['perturbations']} times with "
        + ("isotropic Gaussian noise of sigma {:g} (parameter units)" if settings["scale"] == "isotropic" else
           "Gaussian noise of sigma {:g} times each layer's rms (per layer)").format(settings["sigma"])
        + f", seed {settings['seed']}; score = median perturbed "
        "fitness / unperturbed fitness (Lehman 2018), or against a baseline where fitness is a cost.",
        "",
    ]
    for section in sections:
        verdict, name = section["verdict"], section["landscape"]
        undefined = {m["label"]: m["undefined"] for m in section["methods"] if m["undefined"]}
        if verdict["best"] is None:
            lines.append(f"{name}: no run has a defined score.")
        else:
            line = f"{name}: most robust is {verdict['best']} (median score {verdict['median_score']:.3f})"
            if verdict["tests"]:
                tests = ", ".join(f"{t['other']} p = {_p(t['p'])}" for t in verdict["tests"])
                others = "the other method" if len(verdict["tests"]) == 1 else f"{len(verdict['tests'])} other methods"
                if verdict["significant"]:
                    line += f", significantly more robust than {'each of the ' if len(verdict['tests']) > 1 else ''}" \
                            f"{others} (Mann-Whitney U: {tests})"
                else:
                    line += f", not significantly more robust than {'all ' if len(verdict['tests']) > 1 else ''}" \
                            f"{others} at p < {LEVEL:g} (Mann-Whitney U: {tests})"
            lines.append(line + ".")
            if verdict["untested"]:
                lines.append(f"  not tested against {', '.join(verdict['untested'])}: fewer than two defined scores.")
        if undefined:
            lines.append("  no defined score for " + ", ".join(f"{k} ({v} run(s))" for k, v in undefined.items())
                         + ": fitness at the final mean not above the baseline, so a ratio would mean nothing; "
                         "their perturbed fitness is in the violins.")
        if section["baseline"] != "zero (Lehman)":
            lines.append(f"  scores against baseline {section['baseline']!s} (the fitness that counts as no performance).")
    return lines


def _p(value) -> str:
    if value is None:
        return "n/a"
    return f"{value:.2g}" if value >= 1e-4 else f"{value:.1e}"


def _number(value, digits: int = 4) -> str:
    return "n/a" if value is None else f"{value:.{digits}g}"


def _range(values, joiner: str) -> str:
    return "n/a" if values is None else joiner.join(_number(v) for v in values)


def _table(kind: str, caption: str, headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """An HTML table of already formatted cells (escaped here)."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(cell))}</td>" for cell in row) + "</tr>" for row in rows)
    return f"<table class='{kind}'><caption>{html.escape(caption)}</caption><tr>{head}</tr>{body}</table>"


def _methods_table(section: dict) -> str:
    return _table("methods", "Robustness by method", (
        "method", "runs", "undefined", "median score", "score IQR", "median unperturbed", "median perturbed",
    ), [(m["label"], m["runs"], m["undefined"], _number(m["median_score"]), _range(m["score_quartiles"], " - "),
         _number(m["median_unperturbed"]), _number(m["median_perturbed"])) for m in section["methods"]])


def _comparisons_table(section: dict) -> str:
    if not section["comparisons"]:
        return ""
    return _table("comparisons", "Scores compared (a against b)", (
        "a", "b", "runs", "Mann-Whitney p", "Welch p", "Cliff's delta", "Hedges' g", "median a - b",
        "95 % bootstrap CI",
    ), [(c["a"], c["b"], f"{c['n_a']} / {c['n_b']}", _p(c["mann_whitney_p"]), _p(c["welch_p"]),
         _number(c["cliffs_delta"], 3), _number(c["hedges_g"], 3), _number(c["median_difference"]),
         _range(c["median_difference_ci"], " to ")) for c in section["comparisons"]])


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


_STYLE = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1100px; color: #222; }
pre.summary { white-space: pre-wrap; background: #f6f6f6; padding: 1em; border-radius: 4px; }
section.landscape { margin-top: 2.5em; border-top: 1px solid #ddd; }
div.plotly-graph-div { margin: 1em 0; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
caption { text-align: left; font-weight: bold; padding: 0.3em 0; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th:first-child, td:first-child, td:nth-child(2) { text-align: left; }
footer { margin-top: 3em; color: #777; font-size: 0.85em; }
"""
