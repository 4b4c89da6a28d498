"""The whole study from Python: what ``sigmascope robustness`` and ``sigmascope report`` do, a
call each, with the command line's defaults and numbers.

    >>> records = [optimizers.run(es, task, iterations=200, seed=s) for s in range(3)]
    >>> robustness.study(records, sigma=0.05)          # prints as `sigmascope robustness` does
    >>> robustness.report(records, "report.html")      # writes what `sigmascope report` writes

``study`` perturbs each run's final mean (Lehman et al. 2018, section 4: the robustness score,
median(perturbed) over unperturbed against a baseline) or, with ``dynamics``, the world it acts
in, and compares the methods (one label on one landscape, its seeds the runs: Mann-Whitney U,
Welch, Cliff's delta, bootstrap intervals). ``sigmascope robustness`` is this function behind its
flags, so the two give the same numbers bit for bit on the same records; ``robustness.report``
(the module, callable) is ``report.build`` and ``report.write``, as ``sigmascope report`` calls
them. The command line turns JAX's x64 mode on; from Python without it the studies run in
float32 and warn (``robustness.PrecisionWarning``).

Records are taken as ``RunRecord`` objects, paths of ``*.run.npz`` files, folders of them, or a
list of any of these; ``point`` makes a solution found elsewhere (a ``.npy`` vector) a one-point
run, as ``--theta`` does. The defaults below are the commands' (``sigmascope/commands/common.py``
declares the same values on its flags, without importing JAX; a test holds the two together).
"""

from __future__ import annotations

import json
import math
import numbers
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from sigmascope.optimizers.records import RunRecord, find_records
from sigmascope.robustness import runs as robust
from sigmascope.robustness.dynamics import EPISODES, POINTS, parse_factors
from sigmascope.robustness.perturb import RobustnessError
from sigmascope.robustness.report_model import choose_baseline

SIGMA = 0.05  # the report's perturbation scale (parameter units) when none is given
PERTURBATIONS = 1000  # perturbations per study (Lehman et al. 2018 use 1000)
REPEATS = 1  # evaluations of each point, averaged (stochastic landscapes only)
SEED = 0  # the seed of the perturbations, the episodes and the bootstrap intervals
BASELINE = "auto"  # Lehman's 0 unless a landscape's recorded fitness is never positive, then the start

__all__ = ["BASELINE", "EPISODES", "PERTURBATIONS", "POINTS", "REPEATS", "SEED", "SIGMA", "Study", "Written",
           "check", "factors", "point", "records_of", "study"]


def records_of(records) -> list[tuple[str, RunRecord]]:
    """``(source, record)`` pairs, in order, of a ``RunRecord``, a path of a ``*.run.npz`` file, a
    folder of them (searched recursively, sorted, as the commands do) or a list of any of these
    (also ``(source, record)`` pairs, which pass as they are). ``source`` is what the results
    name a run by: the file's path as given, or ``records[i]`` for a record given as an object.
    ``RobustnessError`` for anything else; ``RecordError`` for a file that is no run record
    (loading checks every declared size before reading)."""
    single = isinstance(records, (RunRecord, str, os.PathLike))
    items = [records] if single else records
    if not isinstance(items, Sequence) and not hasattr(items, "__iter__"):
        raise RobustnessError(f"records must be run records, paths of *.run.npz files or folders of them, or a "
                              f"list of these; got {type(records).__name__}")
    loaded: list[tuple[str, RunRecord]] = []
    for index, item in enumerate(items):
        where = "record" if single else f"records[{index}]"
        if isinstance(item, RunRecord):
            loaded.append((where, item))
        elif isinstance(item, tuple) and len(item) == 2 and isinstance(item[1], RunRecord):
            loaded.append((str(item[0]), item[1]))
        elif isinstance(item, (str, os.PathLike)):
            path = Path(item)
            if not path.exists():
                raise RobustnessError(f"{path} does not exist")
            files = find_records([path])
            if not files:
                raise RobustnessError(f"no run records (*.run.npz) in {path}")
            loaded.extend((str(file), RunRecord.load(file)) for file in files)
        else:
            raise RobustnessError(f"{where} is a {type(item).__name__}: give run records, paths of *.run.npz "
                                  "files or folders of them")
    if not loaded:
        raise RobustnessError("no run records: give run records, paths of *.run.npz files or folders of them")
    return loaded


def point(landscape, theta, label: str | None = None) -> RunRecord:
    """A solution found elsewhere as a one-point run on ``landscape``, what ``--theta`` makes:
    ``theta`` an array (n,) or a file (a ``.npy`` vector, an ``.npz`` holding ``theta``, or a run
    record's final mean), read within the bounds of the landscape's dimension. Its fitness is
    measured once, with the drivers' evaluation key of seed 0. ``label`` names it among the
    methods (default: the file's name, or "point")."""
    from sigmascope.optimizers.point import load_point, point_record

    source = "a parameter vector"
    if isinstance(theta, (str, os.PathLike)):
        path = Path(theta)
        if not path.exists():
            raise RobustnessError(f"{path} does not exist")
        source, label = str(path), label or path.name.split(".")[0]
        theta, _ = load_point(path, landscape.dimension)
    return point_record(landscape, theta, source=source, label=label or "point")


@dataclass(frozen=True)
class Study:
    """What ``study`` found: ``runs``, one entry per run in the order given (its identity and
    every number of ``robustness.score`` or of a dynamics study); ``methods``, per method the
    scores, their median and quartiles; ``comparisons``, every pair of methods on one landscape.
    ``data`` is what ``sigmascope robustness --json`` prints, ``str()`` what it prints."""

    runs: list[dict]
    methods: list[dict]
    comparisons: list[dict]
    settings: dict = field(default_factory=dict)

    @property
    def scores(self) -> list[float | None]:
        """Each run's robustness score (None where it is undefined: see its entry's ``note``)."""
        return [entry["score"] for entry in self.runs]

    @property
    def data(self) -> dict:
        """The JSON of ``sigmascope robustness --json``: one run's entry, or runs, methods and
        comparisons."""
        if len(self.runs) == 1:
            return self.runs[0]
        return {"runs": self.runs, "methods": self.methods, "comparisons": self.comparisons}

    def to_json(self) -> str:
        return json.dumps(self.data, indent=1)

    def lines(self) -> list[str]:
        """The command's text, line by line."""
        return _lines(self)

    def __str__(self) -> str:
        return "\n".join(self.lines())

    def __repr__(self) -> str:  # a notebook shows the result as the command prints it
        return str(self)


@dataclass(frozen=True)
class Written:
    """What ``robustness.report`` wrote: ``report`` (the typed model, ``report_model.Report``)
    and the files (``html``, ``json``, ``pngs``; ``bytes`` of the page). Shown as the command
    prints it: the summary and where the files are."""

    report: object
    files: dict

    @property
    def html(self) -> Path:
        return self.files["html"]

    @property
    def json(self) -> Path:
        return self.files["json"]

    def __repr__(self) -> str:
        lines = [*self.report.summary,
                 f"report   {self.html}  ({self.files['bytes'] / 1e6:.1f} MB, {len(self.report.figures)} figures)",
                 f"numbers  {self.json}"]
        if self.files["pngs"]:
            lines.append(f"pictures {len(self.files['pngs'])} PNG files")
        return "\n".join(lines)


def study(records, sigma: float | None = None, perturbations: int = PERTURBATIONS, repeats: int = REPEATS,
          seed: int = SEED, baseline=BASELINE, per_layer: bool = False, dynamics=None, points: int = POINTS,
          episodes: int = EPISODES) -> Study:
    """``sigmascope robustness``: a perturbation study of each run's final mean at ``sigma``
    (parameter units; with ``per_layer``, relative to each layer's rms), ``perturbations`` draws,
    each point evaluated ``repeats`` times; or, with ``dynamics`` (``{"mass": (0.7, 1.3)}`` or
    ``"mass=0.7:1.3,friction"``), a study of the world (``robustness.dynamics``: a sweep of
    ``points`` values per factor, ``episodes`` episodes each, and a domain-randomized score). One
    of the two, as on the command line. ``baseline``: "auto" (the report's rule, per landscape),
    "zero" (Lehman's), "start" (each run's first fitness) or a number. Runs of one landscape are
    studied in one batch, every run with the same draws (common random numbers)."""
    if (sigma is None) == (dynamics is None):
        raise RobustnessError("give sigma= (perturb the parameters) or dynamics= (perturb the world), "
                              "one study at a time")
    if dynamics is not None and per_layer:
        raise RobustnessError("per_layer scales parameter perturbations; it does not apply to dynamics")
    check(sigma, perturbations, repeats)
    dynamics = factors(dynamics)
    loaded = records_of(records)
    entries: list = [None] * len(loaded)
    for chosen, indices in by_baseline(loaded, baseline):  # the runs of each landscape share a study
        group = [loaded[i] for i in indices]
        if dynamics is not None:
            studied = robust.study_runs_dynamics(group, dynamics, points, episodes, seed, chosen)
        else:
            studied = [per_sigma[0][0] for per_sigma in robust.study_runs(  # one sigma: each run's only study
                group, [sigma], perturbations, repeats, seed, chosen, per_layer)]
        for i, entry in zip(indices, studied):
            entries[i] = entry
    methods = robust.methods(entries) if len(entries) > 1 else []
    comparisons = robust.comparisons(methods, seed=seed) if len(entries) > 1 else []
    settings = {"sigma": sigma, "perturbations": perturbations, "seed": seed, "dynamics": dynamics}
    return Study(entries, methods, comparisons, settings)


def check(sigma, perturbations: int, repeats: int) -> None:
    """The command line's refusals of a study's settings, in the API's words, before any record
    is read (``sigma`` None: no parameter study)."""
    if sigma is not None and not (_number(sigma) and math.isfinite(sigma) and sigma > 0):
        raise RobustnessError(f"sigma must be a number > 0 (parameter units), got {sigma!r}")
    for name, value in (("perturbations", perturbations), ("repeats", repeats)):
        if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < 1:
            raise RobustnessError(f"{name} must be an integer >= 1, got {value!r}")


def factors(dynamics) -> dict | None:
    """The world's factors to perturb: None, a dict factor -> (low, high), or the command line's
    text (``"mass=0.7:1.3,friction"``, ``robustness.dynamics.parse_factors``)."""
    if not isinstance(dynamics, str):
        return dynamics
    try:
        return parse_factors(dynamics)
    except ValueError as error:
        raise RobustnessError(f"dynamics: {error}") from None


def by_baseline(loaded: Sequence[tuple[str, RunRecord]], chosen) -> list[tuple[object, list[int]]]:
    """(baseline, indices of the runs scored against it): one ``chosen`` baseline for all runs,
    or with "auto" (or None) the report's rule per landscape (``report_model.choose_baseline``),
    so that ``study`` and ``report`` score the same runs alike."""
    if chosen not in (None, "auto"):
        if not (chosen in ("zero", "start") or _number(chosen)):
            raise RobustnessError(f"baseline must be 'auto', 'zero', 'start' or a number, got {chosen!r}")
        return [(chosen, list(range(len(loaded))))]
    by_landscape: dict[str, list[int]] = {}
    for i, (_, record) in enumerate(loaded):
        by_landscape.setdefault(record.landscape.get("name"), []).append(i)
    return [(choose_baseline("auto", [loaded[i][1] for i in indices]), indices) for indices in by_landscape.values()]


def _number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


# -- for people: what `sigmascope robustness` prints --------------------------------------------


def _lines(result: Study) -> list[str]:
    settings, entries = result.settings, result.runs
    lines: list[str] = []
    if settings.get("dynamics") is not None:
        for entry in entries:
            lines += _dynamics_entry(entry)
        first = entries[0]
        ranges = ", ".join(f"{name} {low:g}:{high:g}" for name, (low, high) in first["factors"].items())
        lines.append(f"{first['draws']} randomized worlds ({ranges}), sweeps of {first['points']} values x "
                     f"{first['episodes']} episodes, seed {settings['seed']}")
        return lines
    for entry in entries:
        lines += _entry(entry)
    if len(entries) > 1:
        lines += _comparison(result.methods, result.comparisons)
    lines.append(f"sigma {settings['sigma']:g}, {settings['perturbations']} perturbations, "
                 f"{entries[0]['repeats']} repeat(s) each")
    return lines


def _share(value) -> str:
    return "undefined" if value is None else f"{100 * value:.1f} %"


def _comparison(rows: list[dict], comparisons: list[dict]) -> list[str]:
    """Per method its median score, then each pair's difference with its 95 % bootstrap
    interval and tests: what ``data`` holds, for people."""
    lines = ["methods (median robustness score, quartiles; runs without a defined score counted apart):"]
    for row in rows:
        quartiles = row["score_quartiles"]
        shown = "undefined" if row["median_score"] is None else (
            f"{row['median_score']:.4f} [{quartiles[0]:.4f}, {quartiles[1]:.4f}]")
        undefined = f", {row['undefined']} undefined" if row["undefined"] else ""
        lines.append(f"  {row['label']} on {row['landscape']}: {shown}  ({row['runs']} runs{undefined})")
    for pair in comparisons:
        head = f"  {pair['a']} - {pair['b']} on {pair['landscape']}:"
        if pair["mann_whitney_p"] is None:
            lines.append(f"{head} {'; '.join(pair['notes'])}")
            continue
        low, high = pair["median_difference_ci"]
        welch = "n/a" if pair["welch_p"] is None else f"{pair['welch_p']:.3g}"
        lines.append(f"{head} median difference {pair['median_difference']:+.4f} (95 % CI {low:+.4f} to "
                     f"{high:+.4f}), Mann-Whitney p {pair['mann_whitney_p']:.3g}, Welch p {welch}, Cliff's delta "
                     f"{pair['cliffs_delta']:+.2f}")
    return lines


def _scored(entry: dict, score: str, numbers: str) -> list[str]:
    """A run's lines: its file, then its label, seed, landscape, ``score`` and ``numbers`` (and
    why an undefined score is undefined)."""
    shown = "undefined" if entry["score"] is None else f"{entry['score']:.4f}"
    lines = [entry["file"],
             f"  {entry['label']} seed {entry['seed']} on {entry['landscape']}: {score} {shown}  {numbers}"]
    if entry["score"] is None:
        lines.append(f"  ({entry['note']})")
    return lines


def _entry(entry: dict) -> list[str]:
    return _scored(entry, "score", f"unperturbed {entry['unperturbed']:.6g}  median {entry['median']:.6g}  "
                                   f"keeping >= 50 %: {_share(entry['keeping']['0.5'])}")


def _dynamics_entry(entry: dict) -> list[str]:
    lines = _scored(entry, "dynamics score", f"nominal median {entry['nominal_median']:.6g} (mean "
                                             f"{entry['unperturbed']:.6g}, the score's)  randomized median "
                                             f"{entry['median']:.6g}")
    for name, sweep in entry["sweeps"].items():
        cells = "  ".join(f"{value:g}: {median:.4g}" for value, median in zip(sweep["values"], sweep["median"]))
        lines.append(f"  {name:12s} {cells}")
    return lines
