"""The papers' claims with their uncertainty (sigmascope.recipes.claims, robustness.stats'
censored statistics): against scipy where it has them, by hand where it does not, the verdict
rule, and the report's display of a reproduction's claims."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

from sigmascope.recipes import claims
from sigmascope.robustness import report_model
from sigmascope.robustness.stats import gehan, kaplan_meier_median, percentile_interval


def _scipy_km_median(times, censored):
    """The smallest time with S(t) <= 1/2 from scipy.stats.ecdf's Kaplan-Meier estimate."""
    result = stats.ecdf(stats.CensoredData(uncensored=times[~censored], right=times[censored]))
    below = np.nonzero(result.sf.probabilities <= 0.5 + 1e-12)[0]
    return result.sf.quantiles[below[0]] if below.size else np.inf


def test_the_kaplan_meier_median_is_scipys():
    rng = np.random.default_rng(0)
    for _ in range(300):
        n = int(rng.integers(2, 10))
        times = rng.integers(1, 12, n).astype(float)  # ties on purpose
        censored = rng.random(n) < 0.4
        censored[0] = False  # scipy needs one event
        assert kaplan_meier_median(times, censored) == _scipy_km_median(times, censored), (times, censored)
    # vectorized over resamples, as the bootstrap calls it
    rows = np.array([[3.0, 1.0, 2.0], [5.0, 5.0, 5.0]])
    assert kaplan_meier_median(rows, np.array([[False] * 3, [True] * 3])).tolist() == [2.0, np.inf]


def test_gehans_test_on_a_hand_worked_example():
    """a = 1, 2, 6+ against b = 4, 5+, 7 (+: censored, never got there). Pairs, a against b:
    1 and 2 are surely below all three (-6); 6+ is surely above 4 (+1) and undecided against 5+
    and 7 (0): W = -5. Each value's score against the pooled six: -5, -3, 3 (a), -1, 3, 3 (b);
    of the 20 ways to pick a's three, 8 give |sum| >= 5 (the 4 with both -5 and -3, and the 4
    of three among 3, -1, 3, 3): p = 0.4."""
    assert gehan([1, 2, 6], [4, 5, 7], [False, False, True], [False, True, False]) == (-5.0, 0.4)
    # every a surely below every b: the most extreme of C(6, 3) = 20 splits, both tails
    assert gehan([1, 2, 3], [4, 5, 6], None, [False, True, True]) == (-9.0, 0.1)


def test_without_censoring_gehans_test_is_mann_whitneys_exact_test():
    rng = np.random.default_rng(1)
    for _ in range(50):
        a, b = rng.normal(size=int(rng.integers(2, 8))), rng.normal(size=int(rng.integers(2, 8)))
        w, p = gehan(a, b)
        reference = stats.mannwhitneyu(a, b, method="exact")
        assert w == pytest.approx(2 * reference.statistic - a.size * b.size)
        assert p == pytest.approx(reference.pvalue)


def test_the_claims_mann_whitney_p_and_bootstrap_interval_are_scipys():
    rng = np.random.default_rng(2)
    a, b = rng.normal(1.0, 1.0, 12), rng.normal(0.0, 1.0, 9)
    claim = claims.compare("a above b", a, b, ("a", "b"), statistic="difference")
    assert claim["p_value"] == pytest.approx(stats.mannwhitneyu(a, b).pvalue)
    assert claim["estimate"] == pytest.approx(np.median(a) - np.median(b))
    reference = stats.bootstrap((a, b), lambda x, y, axis: np.median(x, axis=axis) - np.median(y, axis=axis),
                                method="percentile", n_resamples=claims.RESAMPLES, random_state=7)
    interval = reference.confidence_interval
    assert claim["ci95"] == pytest.approx([interval.low, interval.high], abs=0.1)  # two Monte Carlo estimates


def test_the_interval_covers_a_known_difference_about_95_percent_of_the_time():
    """200 data sets of 25 + 25 normal values whose medians differ by 1."""
    rng = np.random.default_rng(3)
    covered = 0
    for k in range(200):
        claim = claims.compare("", rng.normal(1.0, 1.0, 25), rng.normal(0.0, 1.0, 25), ("a", "b"),
                               statistic="difference", seed=k, resamples=2000)
        covered += claim["ci95"][0] <= 1.0 <= claim["ci95"][1]
    assert 0.9 <= covered / 200 <= 0.99


@pytest.mark.parametrize(("ci", "p", "claimed", "expected"), [
    ([1.2, 3.0], 0.01, "above", "held"),
    ([1.2, None], 0.01, "above", "held"),  # unbounded above: a censored median
    ([1.2, 3.0], 0.2, "above", "undecided at 5 seeds"),  # the interval alone is not enough
    ([0.8, 3.0], 0.01, "above", "undecided at 5 seeds"),  # nor the test alone
    ([0.2, 0.9], 0.01, "above", "not held"),
    ([0.2, 0.9], 0.01, "below", "held"),
    ([None, 0.9], 0.3, "above", "not held"),
    (None, None, "above", "undecided at 5 seeds"),
])
def test_the_verdict_rule(ci, p, claimed, expected):
    assert claims.verdict(ci, p, 1.0, claimed, [5, 5]) == expected


def test_undecided_names_the_seeds_of_each_side_when_they_differ():
    assert claims.verdict([0.5, 2.0], 0.5, 1.0, "above", [5, 3]) == "undecided at 5 / 3 seeds"


def test_censored_runs_are_censored_not_the_budget():
    """kurenkov2021's vanilla ES after its noise changed (benchmarks/RESULTS.md): 3 of 5 runs
    never reached the threshold in 500 episodes. Its Kaplan-Meier median is censored, so the
    ratio to Guided-ES's is unbounded above, and Gehan's test decides the claim."""
    guided, vanilla = [183, 69, 78, 126, 147], [418, 500, 500, 500, 462]
    claim = claims.compare("Guided-ES is faster", vanilla, guided, ("vanilla ES", "Guided-ES"),
                           censored=([False, True, True, True, False], [False] * 5), unit="real episodes")
    assert claim["medians"] == {"vanilla ES": None, "Guided-ES": 126.0} and claim["censored"]["vanilla ES"] == 3
    assert claim["estimate"] is None and claim["ci95"][1] is None and claim["ci95"][0] > 1
    assert claim["test"].startswith("Gehan") and claim["p_value"] == pytest.approx(2 / 252)
    assert claim["verdict"] == "held" and claim["held"] and claim["seeds"] == {"vanilla ES": 5, "Guided-ES": 5}
    # Before the noise changed: one run censored, the median 363 against 126
    before = claims.compare("", [484, 363, 165, 275, 500], guided, ("vanilla ES", "Guided-ES"),
                            censored=([False, False, False, False, True], [False] * 5))
    assert before["estimate"] == pytest.approx(363 / 126) and before["ci95"][1] is None


def test_both_medians_censored_leave_the_ratio_unknown():
    claim = claims.compare("", [500, 500, 500], [500, 500, 500], ("a", "b"), censored=([True] * 3, [True] * 3))
    assert claim["estimate"] is None and claim["ci95"] == [1.0, 1.0] and claim["verdict"] == "undecided at 3 seeds"


def test_reaches_a_threshold_within_the_budget():
    six = claims.reaches("", [10, 20, 30, 40, 50, 60], [False] * 6, 500, "m")
    assert six["estimate"] == 30.0 and six["p_value"] == pytest.approx(2 / 64) and six["verdict"] == "held"
    five = claims.reaches("", [10, 20, 30, 40, 50], [False] * 5, 500, "m")
    assert five["p_value"] == pytest.approx(2 / 32) and five["verdict"] == "undecided at 5 seeds"
    never = claims.reaches("", [500] * 5, [True] * 5, 500, "m")
    assert never["estimate"] is None and never["ci95"] == [None, None] and never["verdict"] == "not held"
    assert never["notes"]


def test_fewer_than_two_runs_a_side_are_undecided():
    claim = claims.compare("", [1.0], [2.0, 3.0], ("a", "b"))
    assert claim["ci95"] is None and claim["p_value"] is None and claim["verdict"] == "undecided at 1 / 2 seeds"


def test_the_percentile_interval_takes_infinite_values():
    values = np.concatenate([np.arange(100.0), np.full(10, np.inf)])
    assert percentile_interval(values) == [2.0, np.inf]


def _report(summary_lines):
    settings = report_model.Settings(sigma=0.1, perturbations=10, repeats=1, seed=0, baseline=None, per_layer=False)
    return report_model.Report(title="T", settings=settings, sections=[], runs=[], summary=list(summary_lines))


def test_the_report_takes_a_reproductions_claims_and_writes_their_lines_again(tmp_path):
    claim = claims.compare("a faster than b", [40, 50, 60, 70, 80], [1, 2, 3, 4, 5], ("b", "a"))
    old_lines = ["runs", "", "The paper's claims, as this run checked them (summary.json has the numbers):",
                 "  held: a faster than b"]
    (tmp_path / "summary.json").write_text(json.dumps({"title": "T", "claims": [claim]}))
    report = _report(old_lines)
    report_model.take_claims(report, tmp_path / "summary.json")
    assert report.summary[0] == "runs" and report.summary.count("") == 1
    assert report.summary[-1].startswith("  held: a faster than b: ratio of medians, b / a = 20 (95 % CI ")
    assert "p = 0.0079; 5 / 5 seeds" in report.summary[-1]
    assert report.data["claims"] == [claim]
    report_model.take_claims(report, tmp_path / "summary.json")  # again: the same lines, once
    assert sum(line.startswith("The paper's claims") for line in report.summary) == 1
    other = _report(["runs"])
    (tmp_path / "summary.json").write_text(json.dumps({"title": "another recipe", "claims": [claim]}))
    report_model.take_claims(other, tmp_path / "summary.json")
    assert other.summary == ["runs"] and "claims" not in other.data


def test_claim_rows_show_old_style_and_hostile_claims_as_text():
    rows = [report_model.ClaimRow.of(c) for c in (
        {"claim": "x", "held": True},  # a recipe's plain boolean claim (zhang2020-mujoco)
        {"claim": "<b>y</b>", "verdict": "held", "statistic": "s", "estimate": "NaN", "ci95": ["1", None],
         "p_value": float("nan"), "seeds": {"a": 2}},
    )]
    assert rows[0].line == "  held: x"
    assert (rows[1].estimate, rows[1].interval, rows[1].p_value) == ("n/a", "n/a to inf", "n/a")


def _record(seed, fitness, **run):
    fitness = np.asarray(fitness, dtype=float)
    return SimpleNamespace(seed=seed, fitness=fitness[:-1], final_fitness=float(fitness[-1]),
                           iterations=fitness.size - 1, run=run, final_expected_fitness=float(fitness[-1]),
                           final_mean=np.array([fitness[-1], 0.0]), landscape={"constants": {"optimum_fitness": 0.0}},
                           evaluations=np.arange(fitness.size) * 10)


def test_kurenkov2021_states_its_claims_with_censored_runs():
    from sigmascope.recipes import kurenkov2021 as recipe

    methods = {m.slug: m for m in recipe.METHODS}
    results = []
    for seed in range(5):  # Guided-ES under the threshold at once; vanilla ES never; CMA-ES at the end
        for slug, cost in (("guided-es", 1.0), ("vanilla-es", 18.0), ("cma-es", 2.0 if seed < 3 else 18.0)):
            per = methods[slug].episodes_per_iteration
            results.append((methods[slug], _record(seed, [-18.0, -cost, -cost], episodes_per_iteration=per,
                                                   budget=40)))
    summary = recipe.summarize(results)
    vanilla, cma = summary["claims"]
    assert vanilla["claim"].endswith("than vanilla ES") and vanilla["censored"] == {"vanilla ES": 5,
                                                                                    "Guided-ES (simulator gradient)": 0}
    assert vanilla["ci95"][1] is None and vanilla["verdict"] == "held"
    assert cma["statistic"] == "ratio of Kaplan-Meier medians, CMA-ES / Guided-ES (simulator gradient)"
    assert summary["methods"][1]["median_episodes_to_threshold"] == 40.0  # the old key: the budget


def test_massspring_states_its_claim_censored_at_what_a_run_spent():
    from sigmascope.recipes import kurenkov2021_massspring as recipe

    methods = {m.slug: m for m in recipe.METHODS}
    results = []
    for seed in range(4):
        for slug, distance in (("guided-es", 0.3), ("vanilla-es", 0.3 if seed < 2 else 0.0)):
            per = methods[slug].simulations_per_iteration
            results.append((methods[slug], _record(seed, [0.0, 0.0, distance], simulations_per_iteration=per,
                                                   budget=100)))
    (claim,) = recipe.summarize(results)["claims"]
    assert claim["censored"]["vanilla ES"] == 2 and claim["medians"]["Guided-ES, naive gradient"] == 42.0
    assert claim["verdict"] == "undecided at 4 seeds"


def test_maheswaranathan2019_states_the_orderings_two_steps():
    from sigmascope.recipes import maheswaranathan2019 as recipe

    configs = recipe.configurations()
    results = [(config, _record(seed, [-1.0, -gap * (1 + seed / 10)])) for seed in range(5)
               for config, gap in zip(configs, (0.003, 0.03, 0.06))]
    first, second = recipe.summarize(results)["claims"]
    assert first["statistic"] == "ratio of medians, vanilla ES / Guided-ES"
    assert first["estimate"] == pytest.approx(10.0) and first["verdict"] == "held"
    assert second["estimate"] == pytest.approx(2.0) and second["verdict"] == "held"


def test_lehman2018_states_each_figures_behaviour():
    from sigmascope.recipes import lehman2018 as recipe

    results = []
    for config in recipe.configurations():
        for seed in range(3):
            results.append((config, _record(seed, [0.0, 0.5 + (config.sigma or 0) + seed / 100])))
    found = recipe.summarize(results)["claims"]
    assert [c["figure"] for c in found] == ["fig2", "fig4", "fig5", "fig6-gap", "fig6-cliff"]
    # Here fitness (and radius) grows with sigma: FD ends nearer the origin than ES sigma 0.16 and
    # ES 0.0005 below ES 0.12, the intervals on the other side of 0 (not held needs no test); the
    # others go the claimed way,
    # but 3 seeds a side cannot take the two-sided Mann-Whitney p below 0.1.
    assert [c["verdict"] for c in found] == ["not held"] * 2 + ["undecided at 3 seeds"] * 3


def test_lehman2018_humanoid_claims_take_the_scores():
    from sigmascope.recipes import lehman2018_humanoid as recipe

    methods = [{"label": label, "median_score": float(np.median(s)), "scores": s}
               for label, s in (("ES", [0.7, 0.6, 0.65, 0.75]), ("TRPO", [0.5, 0.45, 0.4, 0.55]),
                                ("GA", [0.25, 0.24, 0.26, 0.2]))]
    comparisons = [{"a": a, "b": b, "mann_whitney_p": 0.03, "welch_p": 0.01, "cliffs_delta": 1.0}
                   for a, b in (("ES", "TRPO"), ("ES", "GA"), ("GA", "TRPO"))]
    found = recipe.claims([{"sigma": 0.02, "methods": methods, "comparisons": comparisons}])
    assert [c["verdict"] for c in found] == ["held"] * 3 and found[2]["cliffs_delta"] == -1.0
    assert found[0]["estimate"] == pytest.approx(0.675 - 0.475) and found[0]["sigma"] == 0.02


def test_the_page_shows_the_claims_table_escaped(tmp_path):
    from sigmascope.robustness import report

    claim = claims.compare("<b>a</b> faster than b", [40, 50, 60, 70, 80], [1, 2, 3, 4, 5], ("b", "a"))
    (tmp_path / "summary.json").write_text(json.dumps({"title": "T", "claims": [claim]}))
    page = _report(["runs"])
    report_model.take_claims(page, tmp_path / "summary.json")
    html = report.render_html(page)
    assert '<table class="claims">' in html and "&lt;b&gt;a&lt;/b&gt; faster than b" in html
    assert "<td>held</td><td>ratio of medians, b / a</td><td>20</td>" in html
