"""``sigmascope robustness RUN... --sigma S``: perturb each run's final mean (Lehman et al. 2018's
robustness score and more); ``--dynamics FACTOR=LOW:HIGH,...``: perturb the world it acts in
instead (sweeps and a domain-randomized score). With several runs, per-method statistics and
pairwise tests, printed and in the JSON.

The baseline follows the report's rule (``report_model.choose_baseline``): without
``--baseline``, Lehman's score (baseline 0) unless a landscape's recorded fitness is never
positive (a cost, where every score against 0 would be undefined), then each run's fitness at
its start; so ``robustness`` and ``report`` score the same runs alike.

The studies, the statistics and the text are ``robustness.study``'s (``robustness/api.py``):
this command is that function behind its flags, so Python and the command line agree bit for
bit."""

from __future__ import annotations

from pathlib import Path

from sigmascope.commands.common import (
    UsageError,
    add_dynamics_flags,
    add_runs_argument,
    add_study_flags,
    check_output_file,
    load_runs_and_points,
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
    from sigmascope.robustness import api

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
    result = api.study(loaded, sigma=args.sigma, perturbations=args.perturbations, repeats=args.repeats,
                       seed=args.seed, baseline=api.BASELINE if args.baseline is None else args.baseline,
                       per_layer=args.per_layer, dynamics=args.dynamics, points=args.points,
                       episodes=args.episodes)
    text = result.to_json()
    if args.out:
        write_text(args.out, text)
    if args.json:
        print(text)
        return 0
    lines = result.lines()  # the API's text: the last line says how the studies were made
    if args.out:
        lines[-1] += f"; wrote {args.out}"
    print("\n".join(lines))
    return 0
