"""``sigmascope robustness RUN... --sigma S``: perturb each run's final mean (Lehman et al. 2018's
robustness score and more); ``--dynamics FACTOR=LOW:HIGH,...``: perturb the world it acts in
instead (sweeps and a domain-randomized score). With several runs, per-method statistics and
pairwise tests."""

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
    if args.dynamics is not None:
        entries = robust.study_runs_dynamics(loaded, args.dynamics, args.points, args.episodes, args.seed,
                                             args.baseline)
    else:
        studied = robust.study_runs(loaded, [args.sigma],
                                    args.perturbations, args.repeats, args.seed, args.baseline, args.per_layer)
        entries = [per_sigma[0][0] for per_sigma in studied]  # one sigma: each run's only study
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
    print(f"sigma {args.sigma:g}, {args.perturbations} perturbations, {entries[0]['repeats']} repeat(s) each{wrote}")
    return 0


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
