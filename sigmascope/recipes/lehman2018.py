"""Recipe: Lehman, Chen, Clune & Stanley (2018), "ES Is More Than Just a Traditional
Finite-Difference Approximator", Figures 2 to 6 (and Figure 3 drawn from the same runs).

The paper gives the sigmas; everything else is sigmascope's choice, documented here and in
docs/landscapes.md:

- ES: OpenAI-ES with raw fitness (``shaping="none"``), so that it follows the gradient of the
  Gaussian-smoothed fitness the paper reasons about; 100 candidates (50 antithetic pairs);
  Adam with learning rate min(0.005, 2 sigma). Adam because plain SGD with a fixed step is
  unstable at the landscapes' discontinuities for small sigma (the smoothed donut wall has a
  slope of about 1 / (sigma sqrt(2 pi)) = 200 at sigma 0.002); the cap of two sigmas per step
  keeps an ES from stepping further than it samples, which is what lets sigma 0.0005 follow the
  narrowing path to where it is only a few thousandths wide.
- Finite differences: central, epsilon 1e-7, float64, plain fixed-step gradient ascent with
  learning rate 0.011 (0.01 would make the follower, climbing the ramp's exact slope 0.5 from
  x = -0.9, land exactly on the gap's edge x = 0, where a difference straddling the step
  reports a gradient of 10^6); momentum 0.9 for Figure 6c/6f. On the ramp a follower that
  enters the gap glides about lr * 0.5 * mu / (1 - mu)^2, so the crossing threshold is mu of
  about 0.8, as the paper reports. The paper's section 2.1 writes the *forward* difference;
  central is kept on purpose, because the follower stands for the gradient in the paper's
  argument, and the forward difference's error, epsilon f''/2, is not small where the path is
  narrow: on Figure 4's path a forward follower (seed 0) drifts off the ridge to y = 0.03 and
  stops at x = 0.59 (fitness 0.70), where the central one walks the ridge to x = 1.005
  (0.999). On the other four landscapes the two end within 1e-7 of each other.
  ``FiniteDifference(scheme="forward")`` and ``sigmascope run --scheme forward`` give the
  forward follower.
- 3000 iterations, every run from the landscape's start (-0.9, 0); seeds 0-9 by default. The
  unstated middle sigma of Figure 4 is 0.03. ES runs in float32, finite differences in float64.

All ES runs are one compiled call and all finite-difference runs another.

The summary's ``claims`` state what each figure shows as a comparison of two configurations'
final points across seeds (``CLAIMS``): the difference of their medians of the fitness at the
final mean (or, on the donut, of its distance from the origin), with its bootstrap interval and
the Mann-Whitney U test (``sigmascope.recipes.claims``).
The finite-difference runs are deterministic (every seed ends at the same point), which the
rank test takes as ties.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from sigmascope import landscapes
from sigmascope.optimizers import FiniteDifference, OpenES, RunRecord, run_fused
from sigmascope.recipes import claims as claiming
from sigmascope.recipes.curves import Progress
from sigmascope.viewer import static

NAME = "lehman2018"
TITLE = "Lehman et al. 2018: ES is more than a finite-difference approximator (Figures 2-6)"

ITERATIONS = 3000
POPULATION = 100
ES_MAX_LEARNING_RATE = 0.005
FD_LEARNING_RATE = 0.011
FD_EPSILON = 1e-7
POPULATION_EVERY = 50  # keep the population of every 50th iteration for viewers
DEFAULT_SEEDS = tuple(range(10))


@dataclass(frozen=True)
class Configuration:
    figure: str  # e.g. "fig2"
    landscape: str
    method: str  # "es" or "fd"
    sigma: float | None = None
    momentum: float = 0.0

    @property
    def learning_rate(self) -> float:
        if self.method == "es":
            return min(ES_MAX_LEARNING_RATE, 2 * self.sigma)
        return FD_LEARNING_RATE

    @property
    def label(self) -> str:
        if self.method == "es":
            return f"ES sigma {self.sigma:g}"
        return "FD" + (f" momentum {self.momentum:g}" if self.momentum else "")

    @property
    def slug(self) -> str:
        if self.method == "es":
            return f"es-sigma{self.sigma:g}"
        return "fd" + (f"-momentum{self.momentum:g}" if self.momentum else "")


FIGURES = {
    "fig2": ("donut", (0.16, 0.04, 0.002), (0.0,)),
    "fig4": ("narrowing-path", (0.12, 0.03, 0.0005), (0.0,)),
    "fig5": ("fleeting-peaks", (0.16, 0.048, 0.002), (0.0,)),
    "fig6-gap": ("gradient-gap", (0.18,), (0.0, 0.9)),
    "fig6-cliff": ("gradient-cliff", (0.18,), (0.0, 0.9)),
}

# What each figure shows, as (figure, higher, lower, measure, why): the first configuration's
# final mean is claimed higher in ``measure`` ("fitness" at it, or "radius", its distance from the
# origin) than the second's (docs/landscapes.md, "Results with those settings").
CLAIMS = (
    ("fig2", "FD", "ES sigma 0.16", "radius", "wide ES settles in the donut's hole, where its samples do best; FD "
                                              "stops at the hole's edge"),
    ("fig4", "ES sigma 0.0005", "ES sigma 0.12", "fitness", "the narrower the distribution, the further it "
                                                            "follows the narrowing path"),
    ("fig5", "ES sigma 0.16", "FD", "fitness", "wide ES runs past the fleeting peaks, FD stops on the first"),
    ("fig6-gap", "ES sigma 0.18", "FD", "fitness", "ES sees across the gap, FD stops in it"),
    ("fig6-cliff", "ES sigma 0.18", "FD momentum 0.9", "fitness", "ES stays on the high side of the cliff, FD "
                                                                  "with momentum glides over it"),
)

# Figure 3: expected fitness against fitness at the mean, from these runs.
FIGURE3 = (("fig2", 0.16), ("fig5", 0.048), ("fig6-gap", 0.18))


def configurations() -> list[Configuration]:
    configs = []
    for figure, (landscape, sigmas, momenta) in FIGURES.items():
        configs += [Configuration(figure, landscape, "es", sigma=s) for s in sigmas]
        configs += [Configuration(figure, landscape, "fd", momentum=m) for m in momenta]
    return configs


def es_optimizer() -> OpenES:
    return OpenES(population_size=POPULATION, shaping="none", update="adam")


def fd_optimizer() -> FiniteDifference:
    return FiniteDifference(epsilon=FD_EPSILON, scheme="central")


# The report written at the end (robustness.report.build's settings). A perturbation of 0.05
# (landscape units; the box is 2.2 wide) is wider than the narrow end of the path and the
# peaks, and smaller than the ramp: it tells a point on a ridge from one on a plateau.
REPORT = {"sigma": 0.05}


def work_units(seeds: Sequence[int]) -> int:
    """Runs, plus records written, plus pictures drawn: what ``progress`` counts."""
    runs = len(configurations()) * len(seeds)
    return 2 * runs + len(FIGURES) + 1


def run_all(
    seeds: Sequence[int] = DEFAULT_SEEDS,
    iterations: int = ITERATIONS,
    progress: Progress | None = None,
) -> list[tuple[Configuration, RunRecord]]:
    """Every configuration for every seed: two compiled calls (ES, then FD)."""
    configs = configurations()
    instances = {name: landscapes.get(name) for name in {c.landscape for c in configs}}
    results: list[tuple[Configuration, RunRecord]] = []
    for method, optimizer in (("es", es_optimizer()), ("fd", fd_optimizer())):
        chosen = [(c, s) for c in configs if c.method == method for s in seeds]
        if progress:
            kind = "ES" if method == "es" else "finite-difference"
            progress(f"{len(chosen)} {kind} runs, one compiled call", 0)
        swept = {"learning_rate": [c.learning_rate for c, _ in chosen]}
        if method == "es":
            swept["sigma"] = [c.sigma for c, _ in chosen]
        else:
            swept["momentum"] = [c.momentum for c, _ in chosen]
        records = run_fused(
            optimizer,
            [instances[c.landscape] for c, _ in chosen],
            iterations,
            seeds=[s for _, s in chosen],
            population_every=POPULATION_EVERY if method == "es" else 0,
            # ES on a 2-D landscape needs no more than float32 (and runs faster in it);
            # finite differences at epsilon 1e-7 need float64.
            dtype="float32" if method == "es" else "float64",
            **swept,
        )
        for (config, _), record in zip(chosen, records):
            record.run.update(
                {"recipe": NAME, "figure": config.figure, "label": config.label, "slug": config.slug}
            )
            results.append((config, record))
        if progress:
            progress("", len(chosen))
    return results


def write(results, out: Path, progress: Progress | None = None) -> dict[str, list[Path]]:
    """Records under ``out/<figure>/`` and one picture per figure, plus Figure 3."""
    written: dict[str, list[Path]] = {"records": [], "pictures": []}
    if progress:
        progress(f"writing {len(results)} run records", 0)
    for config, record in results:
        name = f"{config.landscape}_{config.slug}_seed{record.seed}"
        written["records"].append(record.save(out / config.figure / name))
        if progress:
            progress("", 1)
    if progress:
        progress("drawing pictures", 0)
    for figure, (landscape, _, _) in FIGURES.items():
        records = [r for c, r in results if c.figure == figure]
        written["pictures"].append(
            static.trajectories_png(
                landscapes.get(landscape),
                records,
                out / f"{figure}-{landscape}.png",
                title=f"Lehman et al. 2018 {figure}: {landscape}",
            )
        )
        if progress:
            progress("", 1)
    panels = []
    for figure, sigma in FIGURE3:
        first = min(
            (r for c, r in results if c.figure == figure and c.method == "es" and c.sigma == sigma),
            key=lambda r: r.seed,
        )
        panels.append((f"{first.landscape['name']}, ES sigma {sigma:g}", first))
    written["pictures"].append(
        static.expected_vs_mean_png(
            panels, out / "fig3-expected-vs-mean.png", title="Lehman et al. 2018 Figure 3"
        )
    )
    if progress:
        progress("", 1)
    return written


def summarize(results) -> dict:
    """Per configuration, across seeds: median final point, fitness at it, expected fitness."""
    import numpy as np

    rows = []
    for config in configurations():
        records = [r for c, r in results if c == config]
        if not records:
            continue
        finals = np.array([r.final_mean for r in records])
        rows.append(
            {
                "figure": config.figure,
                "landscape": config.landscape,
                "label": config.label,
                "sigma": config.sigma,
                "learning_rate": config.learning_rate,
                "momentum": config.momentum,
                "seeds": [r.seed for r in records],
                "median_final_mean": np.median(finals, axis=0).tolist(),
                "median_final_fitness": float(np.median([r.final_fitness for r in records])),
                "median_final_expected_fitness": float(
                    np.median([r.final_expected_fitness for r in records])
                ),
                "final_fitnesses": [float(r.final_fitness) for r in records],
                "final_radii": np.linalg.norm(finals, axis=1).tolist(),
            }
        )
    return {"recipe": NAME, "title": TITLE, "iterations": results[0][1].iterations, "configurations": rows,
            "claims": claims(rows)}


def claims(rows: list[dict]) -> list[dict]:
    """Each figure's behaviour (``CLAIMS``) among the configurations ``rows`` hold: the
    difference of the medians of final fitness or radius (higher - lower; both dimensionless)."""
    by_key = {(row["figure"], row["label"]): row for row in rows}
    found = []
    for figure, higher, lower, measure, why in CLAIMS:
        if (figure, higher) in by_key and (figure, lower) in by_key:
            key, what = ("final_fitnesses", "at a higher fitness") if measure == "fitness" else \
                ("final_radii", "further from the origin")
            found.append(claiming.compare(
                f"{figure}: {higher} ends {what} than {lower} ({why})", by_key[figure, higher][key],
                by_key[figure, lower][key], (higher, lower), statistic="difference",
                unit=f"{measure} of the final mean (dimensionless)", figure=figure))
    return found
