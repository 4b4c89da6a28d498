"""The robustness report's numbers as a typed model: what ``robustness.report`` renders and writes.

One ``Section`` per landscape holds the perturbation studies of every run (``Studies``, keyed
by run and sigma), the per-method statistics (``MethodRow``: the score table and the boxes of
Lehman et al. 2018, Figures 7/8), every pairwise comparison (``Comparison``: Mann-Whitney U and
Welch, as Lehman's section 4 compares ES with the GA and TRPO) and the verdict (``Verdict``:
the most robust method and whether it is significantly so). ``Report.data`` is the JSON
sidecar: the same keys the report has always written, so readers of older sidecars keep
working. The numbers themselves come from ``robustness.runs``, as ``sigmascope robustness``'s
do, so the command and the report always agree.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sigmascope.optimizers.records import RunRecord
from sigmascope.robustness import runs as robust
from sigmascope.robustness.dynamics import EPISODES as EPISODES_PER_POINT
from sigmascope.robustness.dynamics import POINTS as POINTS_PER_FACTOR
from sigmascope.robustness.report_world import WorldPart
from sigmascope.robustness.report_world import summary_lines as world_summary

POINTS = 400
FRAMES = 30
POPULATION_POINTS = 600
VIOLIN_POINTS = 2000
GRID = 150
SWEEP = (0.25, 0.5, 1.0, 2.0, 4.0)  # multiples of sigma (each with the study's perturbations)
LEVEL = 0.05  # significance level of the summary's verdicts
LEHMAN_BASELINE = "zero (Lehman)"  # how the sidecar names the baseline of Lehman's own score


@dataclass(frozen=True)
class Settings:
    """How every study of the report is made (the sidecar's ``settings``)."""

    sigma: float
    perturbations: int
    repeats: int
    seed: int  # the studies', the bootstraps' and (see robustness.report) every figure's draws
    baseline: object  # "auto", "zero", "start", None or a number, as asked
    per_layer: bool
    # The world's robustness too (robustness.dynamics): factor -> (low, high), or None.
    dynamics: dict | None = None
    dynamics_points: int = POINTS_PER_FACTOR
    dynamics_episodes: int = EPISODES_PER_POINT

    @property
    def sweep_sigmas(self) -> list[float]:
        return [self.sigma * k for k in SWEEP]

    @property
    def studied_sigmas(self) -> list[float]:
        """The study's sigma and the sweep's, each once (the sweep holds sigma itself: 1.0 x)."""
        return list(dict.fromkeys([self.sigma, *self.sweep_sigmas]))

    @property
    def scale(self) -> str:
        return "per-layer" if self.per_layer else "isotropic"

    def to_dict(self) -> dict:
        world = {"dynamics": {k: list(v) for k, v in self.dynamics.items()}, "dynamics_points": self.dynamics_points,
                 "dynamics_episodes": self.dynamics_episodes} if self.dynamics else {}
        return {"sigma": self.sigma, "perturbations": self.perturbations, "repeats": self.repeats, "seed": self.seed,
                "baseline": self.baseline, "sweep_sigmas": self.sweep_sigmas, "scale": self.scale, **world}


@dataclass(frozen=True)
class Study:
    """One run's final mean perturbed at one sigma."""

    run: int  # the run's place among its landscape's runs
    source: str  # the record's file, as errors and the sidecar name it
    record: RunRecord
    sigma: float
    entry: dict  # the sidecar's row of the run: its identity and every number of robustness.score
    perturbed: np.ndarray  # (N,) fitness of each perturbation

    @property
    def label(self) -> str:
        return self.record.label

    @property
    def score(self) -> float | None:
        return self.entry["score"]


@dataclass(frozen=True)
class Studies:
    """Every study of one landscape's runs, keyed by (run, sigma)."""

    by_key: dict[tuple[int, float], Study]
    runs: int

    def __getitem__(self, key: tuple[int, float]) -> Study:
        return self.by_key[key]

    def at(self, sigma: float) -> list[Study]:
        """Each run's study at ``sigma``, in the runs' order."""
        return [self.by_key[run, sigma] for run in range(self.runs)]


def study(group: Sequence[tuple[str, RunRecord]], settings: Settings, baseline) -> Studies:
    """Every run of ``group`` at every sigma of ``settings``, in one batch per landscape."""
    sigmas = settings.studied_sigmas
    studied = robust.study_runs(group, sigmas, settings.perturbations, settings.repeats, settings.seed,
                                baseline, settings.per_layer)
    # study_runs answers per run, then per sigma, in the order asked: named here once.
    by_key = {(run, sigma): Study(run, source, record, sigma, entry, perturbed)
              for run, ((source, record), per_sigma) in enumerate(zip(group, studied))
              for sigma, (entry, perturbed) in zip(sigmas, per_sigma)}
    return Studies(by_key, len(group))


def choose_baseline(choice, records: Sequence[RunRecord]):
    """The baseline the scores are taken against: None (Lehman's zero), "start" or a number.
    ``"auto"`` is Lehman's unless the recorded fitness is never positive (a cost)."""
    if choice in (None, "zero"):
        return None
    if choice != "auto":
        return choice
    never_positive = all(np.nanmax(np.append(r.fitness, r.final_fitness)) <= 0 for r in records)
    return "start" if never_positive else None


@dataclass(frozen=True)
class MethodRow:
    """One method's (label's) runs on one landscape: their defined scores and medians."""

    landscape: str
    label: str
    runs: int
    scores: list[float]  # the defined scores only
    undefined: int  # runs without a defined score (counted, not hidden)
    median_score: float | None
    score_quartiles: list[float] | None
    median_unperturbed: float
    median_perturbed: float


@dataclass(frozen=True)
class Comparison:
    """Method a against method b by their runs' scores (``robustness.stats.compare``)."""

    landscape: str
    a: str
    b: str
    n_a: int
    n_b: int
    notes: list[str]
    median_a: float | None
    median_b: float | None
    mann_whitney_u: float | None
    mann_whitney_p: float | None
    welch_t: float | None
    welch_p: float | None
    cliffs_delta: float | None
    hedges_g: float | None
    median_difference: float | None
    median_difference_ci: list[float] | None
    mean_difference: float | None
    mean_difference_ci: list[float] | None


@dataclass(frozen=True)
class VerdictTest:
    other: str
    p: float  # Mann-Whitney U, two-sided, best against other


@dataclass(frozen=True)
class Verdict:
    """The most robust method of a landscape and how sure that is."""

    landscape: str
    best: str | None  # None: no run has a defined score
    median_score: float | None
    tests: list[VerdictTest]
    untested: list[str]  # fewer than two defined scores on a side
    significant: bool  # best beats every tested method at LEVEL

    @classmethod
    def from_dict(cls, row: dict) -> Verdict:
        return cls(**{**row, "tests": [VerdictTest(**t) for t in row["tests"]]})


@dataclass
class Section:
    """One landscape of the report."""

    landscape: str
    runs: int
    baseline: object  # LEHMAN_BASELINE, "start" or a number
    methods: list[MethodRow]
    comparisons: list[Comparison]
    verdict: Verdict
    curves: list[dict] = field(default_factory=list)  # per method: fitness at the mean, expected fitness
    figure_ids: list[str] = field(default_factory=list)
    world: WorldPart | None = None  # the dynamics robustness, when the report studies it

    def to_dict(self) -> dict:
        """The sidecar's entry (everything but the figure ids, which only the page needs)."""
        return {"landscape": self.landscape, "runs": self.runs, "baseline": self.baseline,
                "methods": [asdict(m) for m in self.methods], "comparisons": [asdict(c) for c in self.comparisons],
                "verdict": asdict(self.verdict), "curves": self.curves,
                **({"dynamics": self.world.to_dict()} if self.world is not None else {})}


def section(name: str, studies: Studies, settings: Settings, baseline) -> Section:
    """The statistics of one landscape's runs at the study's sigma."""
    entries = [s.entry for s in studies.at(settings.sigma)]
    method_rows = robust.methods(entries)
    comparison_rows = robust.comparisons(method_rows, seed=settings.seed)
    (verdict,) = robust.most_robust(method_rows, comparison_rows, LEVEL)  # one landscape: one verdict
    return Section(landscape=name, runs=studies.runs, baseline=LEHMAN_BASELINE if baseline is None else baseline,
                   # A key robustness.runs adds, or drops, fails here rather than vanishing from the sidecar.
                   methods=[MethodRow(**r) for r in method_rows],
                   comparisons=[Comparison(**c) for c in comparison_rows],
                   verdict=Verdict.from_dict(verdict))


@dataclass
class Report:
    """Every number and figure of a report."""

    title: str
    settings: Settings
    sections: list[Section]
    runs: list[dict]  # every run's entry at the study's sigma (Study.entry)
    summary: list[str] = field(default_factory=list)
    figures: dict[str, dict] = field(default_factory=dict)  # id -> plotly figure dictionary
    claims: list[dict] = field(default_factory=list)  # a recipe's checked claims (``take_claims``)

    @property
    def data(self) -> dict:
        """The JSON sidecar (``claims`` only when the report has them)."""
        return {"title": self.title, "summary": self.summary, "settings": self.settings.to_dict(), "runs": self.runs,
                "landscapes": [s.to_dict() for s in self.sections], **({"claims": self.claims} if self.claims else {})}

    @property
    def claim_rows(self) -> list[ClaimRow]:
        return [ClaimRow.of(claim) for claim in self.claims]


# -- a recipe's claims (sigmascope.recipes.claims), beside the robustness -------------------------

CLAIMS_HEADER = "The paper's claims"  # how the summary's block of claims begins


@dataclass(frozen=True)
class ClaimRow:
    """One claim as the page shows it: every cell text (a claim from a summary.json is the
    writer's data: nothing in it is trusted to be a number)."""

    claim: str
    verdict: str
    statistic: str
    estimate: str
    interval: str
    test: str
    p_value: str
    seeds: str

    @classmethod
    def of(cls, claim: dict) -> ClaimRow:
        interval = claim.get("ci95")
        low, high = interval if isinstance(interval, list) and len(interval) == 2 else (None, None)
        verdict = claim.get("verdict") or ("held" if claim.get("held") else "not held")
        seeds = claim.get("seeds")
        sigma = f" (sigma {_text(claim['sigma'])})" if "sigma" in claim else ""
        estimate = claim.get("estimate")
        unbounded = estimate is None and isinstance(claim.get("medians"), dict) and \
            any(v is not None for v in claim["medians"].values())
        beyond = low is None and high is None and claim.get("notes")  # censored in (almost) every resample
        return cls(claim=f"{claim.get('claim', '')}{sigma}", verdict=str(verdict),
                   statistic=str(claim.get("statistic", "")),
                   estimate=_text(estimate, "unbounded" if unbounded else "n/a"),
                   interval="n/a" if not isinstance(interval, list) else
                   f"{_text(low, 'inf' if beyond else '-inf')} to {_text(high, 'inf')}",
                   test=str(claim.get("test") or ""),
                   p_value=p_value(claim["p_value"]) if _is_number(claim.get("p_value")) else "n/a",
                   seeds=" / ".join(map(str, seeds.values())) if isinstance(seeds, dict) else "")

    @property
    def line(self) -> str:
        if not self.statistic:
            return f"  {self.verdict}: {self.claim}"
        return (f"  {self.verdict}: {self.claim}: {self.statistic} = {self.estimate} (95 % CI {self.interval}); "
                f"{self.test} p = {self.p_value}; {self.seeds} seeds")


def take_claims(report: Report, summary_file: Path) -> None:
    """The hook by which a report shows a recipe's claims: when ``summary_file`` (the
    summary.json that ``sigmascope reproduce`` writes beside its report) exists and is the same
    recipe's (its title is the report's), the report takes its ``claims`` and its summary's block
    of claims (from the line beginning ``CLAIMS_HEADER``) is written again from them, with each
    claim's verdict, estimate, interval and p-value. Otherwise nothing changes."""
    try:
        summary = json.loads(Path(summary_file).read_text())
    except (OSError, ValueError):
        return
    if not isinstance(summary, dict) or summary.get("title") != report.title:
        return
    claims = [c for c in summary.get("claims") or [] if isinstance(c, dict)]
    if not claims:
        return
    report.claims = claims
    start = next((i for i, line in enumerate(report.summary) if line.startswith(CLAIMS_HEADER)), len(report.summary))
    del report.summary[start - 1 if start and report.summary[start - 1] == "" else start:]
    report.summary += ["", f"{CLAIMS_HEADER}, as this run checked them (summary.json has the numbers); held: the 95 % "
                           "bootstrap interval excludes no effect on the claimed side and p < 0.05, not held: it lies "
                           "on the other side:", *(row.line for row in report.claim_rows)]


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _text(value, unbounded: str = "n/a") -> str:
    """A number of a claim; ``unbounded`` for None (an infinite bound or estimate), else n/a."""
    if _is_number(value):
        return f"{value:.3g}"
    return unbounded if value is None else "n/a"


# -- the summary at the top of the page ------------------------------------------------------------


def summary(records: Sequence[RunRecord], sections: Sequence[Section], settings: Settings) -> list[str]:
    """What was run, how it was perturbed, and per landscape which method was most robust."""
    iterations = sorted({r.iterations for r in records})
    seeds = sorted({r.seed for r in records})
    noise = ("isotropic Gaussian noise of sigma {:g} (parameter units)" if settings.scale == "isotropic" else
             "Gaussian noise of sigma {:g} times each layer's rms (per layer)").format(settings.sigma)
    lines = [
        f"{len(records)} run records on {len(sections)} landscape(s): "
        + ", ".join(f"{s.landscape} ({s.runs} runs, {len(s.methods)} methods)" for s in sections) + ".",
        f"Iterations: {', '.join(map(str, iterations))}; seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} distinct).",
        (f"Robustness: each run's final mean perturbed {settings.perturbations} times with {noise}, "
         f"seed {settings.seed}; score = median perturbed fitness / unperturbed fitness (Lehman 2018), "
         "or against a baseline where fitness is a cost."),
        "",
    ]
    for one in sections:
        lines.extend(_section_summary(one))
    return lines


def _section_summary(section: Section) -> list[str]:
    verdict, name = section.verdict, section.landscape
    lines = []
    if verdict.best is None:
        lines.append(f"{name}: no run has a defined score.")
    else:
        line = f"{name}: most robust is {verdict.best} (median score {verdict.median_score:.3f})"
        if verdict.tests:
            tests = ", ".join(f"{t.other} p = {p_value(t.p)}" for t in verdict.tests)
            many = len(verdict.tests) > 1
            others = f"{len(verdict.tests)} other methods" if many else "the other method"
            if verdict.significant:
                line += f", significantly more robust than {'each of the ' if many else ''}{others} " \
                        f"(Mann-Whitney U: {tests})"
            else:
                line += f", not significantly more robust than {'all ' if many else ''}{others} " \
                        f"at p < {LEVEL:g} (Mann-Whitney U: {tests})"
        lines.append(line + ".")
        if verdict.untested:
            lines.append(f"  not tested against {', '.join(verdict.untested)}: fewer than two defined scores.")
    undefined = {m.label: m.undefined for m in section.methods if m.undefined}
    if undefined:
        lines.append("  no defined score for " + ", ".join(f"{k} ({v} run(s))" for k, v in undefined.items())
                     + ": fitness at the final mean not above the baseline, so a ratio would mean nothing; "
                     "their perturbed fitness is in the violins.")
    if section.baseline != LEHMAN_BASELINE:
        lines.append(f"  scores against baseline {section.baseline!s} (the fitness that counts as no performance).")
    if section.world is not None:
        lines.extend(world_summary(name, section.world, p_value, LEVEL))
    return lines


def p_value(value) -> str:
    """A p-value as the summary and the tables print it."""
    if value is None:
        return "n/a"
    return f"{value:.2g}" if value >= 1e-4 else f"{value:.1e}"
