"""``sigmascope report RUN... --out FILE.html``: one self-contained HTML report of runs
(landscapes, learning curves, robustness), a JSON sidecar, optionally PNGs."""

from __future__ import annotations

import time
from pathlib import Path

from sigmascope.commands.common import (
    UsageError,
    add_dynamics_flags,
    add_runs_argument,
    add_study_flags,
    check_output_file,
    load_runs_and_points,
)

NAME = "report"
HELP = "one self-contained HTML report of runs: landscapes, curves, robustness"


def add_arguments(parser) -> None:
    add_runs_argument(parser, points=True)
    parser.add_argument("--out", required=True, type=Path, metavar="FILE.html",
                        help="the report (a .json sidecar beside it)")
    parser.add_argument("--png", type=Path, metavar="DIR", help="also every figure as PNG in DIR (kaleido, Chromium)")
    parser.add_argument("--title", help="the report's title")
    add_study_flags(parser, sigma_required=False)
    add_dynamics_flags(parser, "also perturb the world")


def extras(args) -> list[str]:
    return ["png"] if args.png else []


def run(args) -> int:
    from sigmascope.robustness import api, report

    sigma = api.SIGMA if args.sigma is None else args.sigma
    if not sigma > 0:
        raise UsageError(f"--sigma must be > 0, got {sigma:g}")
    # Every file the report writes, checked before its studies run.
    check_output_file(args.out, suffixes=(".html", ".htm"), example="report.html")
    sidecar = args.out.with_suffix(".json")
    if sidecar.exists() and not sidecar.is_file():
        raise UsageError(f"{sidecar}, where the report's numbers go beside --out {args.out}, is not a file; "
                         "give --out another name")
    if args.png is not None and args.png.exists() and not args.png.is_dir():
        raise UsageError(f"--png {args.png} exists and is not a folder")
    began = time.perf_counter()
    loaded = load_runs_and_points(args)
    built = report.build(loaded, sigma=sigma, perturbations=args.perturbations, repeats=args.repeats,
                         seed=args.seed, baseline="auto" if args.baseline is None else args.baseline, title=args.title,
                         per_layer=args.per_layer, dynamics=args.dynamics, dynamics_points=args.points,
                         dynamics_episodes=args.episodes)
    written = report.write(built, args.out, args.png)
    print("\n".join(built.summary))
    print(f"report   {written['html']}  ({written['bytes'] / 1e6:.1f} MB, {len(built.figures)} figures)")
    print(f"numbers  {written['json']}")
    if args.png:
        print(f"pictures {len(written['pngs'])} PNG files in {args.png}")
    print(f"done in {time.perf_counter() - began:.1f} s")
    return 0
