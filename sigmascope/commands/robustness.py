"""``sigmascope robustness RUN... --sigma S``: perturb each run's final mean (Lehman et al. 2018's
robustness score and more); ``--dynamics FACTOR=LOW:HIGH,...``: perturb the world it acts in
instead (sweeps and a domain-randomized score). With several runs, per-method statistics and
pairwise tests, printed and in the JSON.

The baseline follows the report's rule (``report_model.choose_baseline``): without
``--baseline``, Lehman's score (baseline 0) unless a landscape's recorded fitness is never
positive (a cost, where every score against 0 would be undefined), then each run's fitness at
its start; so ``robustness`` and ``report`` score the same runs alike."""

from __future__ import annotations

import json
from pathlib import Path

from sigmascope.commands.common import (
    UsageError,
    add_dynamics_flags,
    add_runs_argument,
    add_study_flags,
    check_output_file,
    load_runs_and_points,
    share,
)
from sigmascope.util.files import write_text

NAME = "robustness"
HELP = "perturb each run's final mean (Lehman's robustness score) or its world (--dynamics)"


def add_arguments(parser) -> None:
    add_runs_argument(parser, points=True)
    add_study_flags(parser, sigma_required=False, sigma_default=False)
    add_dynamics_flags(parser, "instead of --sigma, perturb the world")
    parser.add_argument("--out", type=Path, metavar="FILE", help="write the results as JSON to FILE")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")


def extras(args) -> list[str]:
    return []


def run(args) -> int:
    from sigmascope.robustness import runs as robust

    if (args.sigma is None) == (args.dynamics is None):
        raise UsageError("give --sigma S (perturb the parameters) or --dynamics FACTORS (perturb the world), "
                         "one study at a time")
    if args.sigma is not None and not args.sigma > 0:
        raise UsageError(f"--sigma must be > 0, got {args.sigma:g}")
    if args.dynamics is not None and args.per_layer:
        raise UsageError("--per-layer scales parameter perturbations; it does not apply to --dynamics")
    if args.out is not None:  # before the studies, not after them
        check_output_file(args.out, example="robustness.json")
    loaded = load_runs_and_points(args)
    entries = [None] * len(loaded)
    for baseline, indices in _by_baseline(loaded, args.baseline):  # the runs of each landscape share a study
        chosen = [loaded[i] for i in indices]
        if args.dynamics is not None:
            studied = robust.study_runs_dynamics(chosen, args.dynamics, args.points, args.episodes, args.seed, baseline)
        else:
            studied = [per_sigma[0][0] for per_sigma in robust.study_runs(  # one sigma: each run's only study
                chosen, [args.sigma], args.perturbations, args.repeats, args.seed, baseline, args.per_layer)]
        for i, entry in zip(indices, studied):
            entries[i] = entry
    if len(entries) == 1:
        result = entries[0]
    else:
        rows = robust.methods(entries)
        result = {"runs": entries, "methods": rows, "comparisons": robust.comparisons(rows, seed=args.seed)}
    text = json.dumps(result, indent=1)
    if args.out:
        write_text(args.out, text)
    if args.json:
        print(text)
        return 0
    wrote = f"; wrote {args.out}" if args.out else ""
    if args.dynamics is not None:
        for entry in entries:
            _print_dynamics_entry(entry)
        first = entries[0]
        ranges = ", ".join(f"{name} {low:g}:{high:g}" for name, (low, high) in first["factors"].items())
        print(f"{first['draws']} randomized worlds ({ranges}), sweeps of {first['points']} values x "
              f"{first['episodes']} episodes, seed {args.seed}{wrote}")
        return 0
    for entry in entries:
        _print_entry(entry)
    if len(entries) > 1:
        _print_comparison(result["methods"], result["comparisons"])
    print(f"sigma {args.sigma:g}, {args.perturbations} perturbations, {entries[0]['repeats']} repeat(s) each{wrote}")
    return 0


def _by_baseline(loaded, chosen) -> list[tuple[object, list[int]]]:
    """(baseline, indices of the runs scored against it): ``--baseline`` for all runs, or the
    report's rule per landscape (``choose_baseline("auto", ...)``)."""
    from sigmascope.robustness.report_model import choose_baseline

    if chosen is not None:
        return [(chosen, list(range(len(loaded))))]
    by_landscape: dict[str, list[int]] = {}
    for i, (_, record) in enumerate(loaded):
        by_landscape.setdefault(record.landscape.get("name"), []).append(i)
    return [(choose_baseline("auto", [loaded[i][1] for i in indices]), indices) for indices in by_landscape.values()]


def _print_comparison(rows: list[dict], comparisons: list[dict]) -> None:
    """Per method its median score, then each pair's difference with its 95 % bootstrap
    interval and tests: what ``--json`` holds, for people."""
    print("methods (median robustness score, quartiles; runs without a defined score counted apart):")
    for row in rows:
        quartiles = row["score_quartiles"]
        shown = "undefined" if row["median_score"] is None else (
            f"{row['median_score']:.4f} [{quartiles[0]:.4f}, {quartiles[1]:.4f}]")
        undefined = f", {row['undefined']} undefined" if row["undefined"] else ""
        print(f"  {row['label']} on {row['landscape']}: {shown}  ({row['runs']} runs{undefined})")
    for pair in comparisons:
        head = f"  {pair['a']} - {pair['b']} on {pair['landscape']}:"
        if pair["mann_whitney_p"] is None:
            print(f"{head} {'; '.join(pair['notes'])}")
            continue
        low, high = pair["median_difference_ci"]
        welch = "n/a" if pair["welch_p"] is None else f"{pair['welch_p']:.3g}"
        print(f"{head} median difference {pair['median_difference']:+.4f} (95 % CI {low:+.4f} to {high:+.4f}), "
              f"Mann-Whitney p {pair['mann_whitney_p']:.3g}, Welch p {welch}, Cliff's delta "
              f"{pair['cliffs_delta']:+.2f}")


def _print_entry(entry: dict) -> None:
    shown = "undefined" if entry["score"] is None else f"{entry['score']:.4f}"
    print(f"{entry['file']}\n  {entry['label']} seed {entry['seed']} on {entry['landscape']}: score {shown}  "
          f"unperturbed {entry['unperturbed']:.6g}  median {entry['median']:.6g}  "
          f"keeping >= 50 %: {share(entry['keeping']['0.5'])}")
    if entry["score"] is None:
        print(f"  ({entry['note']})")


def _print_dynamics_entry(entry: dict) -> None:
    shown = "undefined" if entry["score"] is None else f"{entry['score']:.4f}"
    print(f"{entry['file']}\n  {entry['label']} seed {entry['seed']} on {entry['landscape']}: dynamics score {shown}  "
          f"nominal {entry['unperturbed']:.6g}  randomized median {entry['median']:.6g}")
    if entry["score"] is None:
        print(f"  ({entry['note']})")
    for name, sweep in entry["sweeps"].items():
        cells = "  ".join(f"{value:g}: {median:.4g}" for value, median in zip(sweep["values"], sweep["median"]))
        print(f"  {name:12s} {cells}")
