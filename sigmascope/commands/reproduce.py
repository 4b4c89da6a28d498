"""``sigmascope reproduce PAPER --out DIR``: a paper's runs, figures, summary and report, in one
command. The recipes are declared in ``sigmascope.recipes.RECIPES``. ``--log DIR`` also writes each
run's per-iteration scalars (``sigmascope.scalar_log``) from its record, when the recipe's runs return."""

from __future__ import annotations

import json
import time
from pathlib import Path

from sigmascope import recipes
from sigmascope.commands.common import (
    UsageError,
    add_backend_flags,
    backend,
    check_writable,
    console,
    parse_seeds,
    positive_int,
    removed_if_refused,
    wants_ray,
)
from sigmascope.commands.run_common import open_log
from sigmascope.util.files import write_text

NAME = "reproduce"
HELP = "reproduce a paper's figures"


def add_arguments(parser) -> None:
    budgets = "; ".join(f"{r.budget} for {r.name}" for r in recipes.RECIPES.values() if r.budget != "iterations")
    parser.add_argument("paper", help=f"paper: {', '.join(sorted(recipes.RECIPES))}")
    parser.add_argument("--out", required=True, type=Path, help="folder for records and pictures")
    parser.add_argument("--seeds", type=parse_seeds, help="seeds (default: the recipe's)")
    add_backend_flags(parser)
    parser.add_argument("--iterations", type=positive_int,
                        help=f"override the recipe's budget (iterations; {budgets})")
    fulls = "; ".join(f"{r.name}: {r.full}" for r in recipes.RECIPES.values() if r.full)
    parser.add_argument("--full", action="store_true",
                        help=f"the paper's own scale, not the scaled-down default ({fulls})")
    parser.add_argument("--log", type=Path, metavar="DIR",
                        help="also write each run's per-iteration scalars to DIR: <run>.csv, and TensorBoard event "
                             "files in <run>/ with the tensorboard extra")


def extras(args) -> list[str]:
    declared = recipes.RECIPES.get(args.paper)  # an unknown paper is refused when it runs
    return [*(declared.extras if declared else ()), *(["ray"] if wants_ray(args) else [])]


def run(args) -> int:
    declared = recipes.declared(args.paper)
    if not declared.takes_backend and wants_ray(args):
        takers = ", ".join(r.name for r in recipes.RECIPES.values() if r.takes_backend)
        raise UsageError(f"{args.paper} runs as compiled JAX calls in this process; --backend ray applies to "
                         f"the recipes of MuJoCo tasks ({takers})")
    if args.full and not declared.full:
        with_full = ", ".join(r.name for r in recipes.RECIPES.values() if r.full)
        raise UsageError(f"{args.paper} has no --full variant (recipes with one: {with_full})")
    # A reproduction refused once --out is made (a bad --log) leaves no empty folder behind.
    with removed_if_refused(args.out), removed_if_refused(args.log):
        check_writable(args.out)
        log = open_log(args.log)
        return _reproduce(args, declared, declared.load(), log)


def _reproduce(args, declared, recipe, log) -> int:
    """The recipe's runs, pictures, summary and report into the checked --out."""
    scale = {"full": True} if args.full else {}  # only recipes that declare a full variant take it
    out = console()
    began = time.perf_counter()
    # A recipe with a --full variant also has FULL_SEEDS and FULL_ITERATIONS.
    prefix = "FULL_" if args.full else "DEFAULT_"
    seeds = args.seeds if args.seeds is not None else list(getattr(recipe, f"{prefix}SEEDS"))
    iterations = args.iterations or getattr(recipe, "FULL_ITERATIONS" if args.full else "ITERATIONS")
    out.print(f"[bold]{recipe.TITLE}[/bold]" + (" (--full)" if args.full else ""))
    out.print(f"{len(recipe.configurations(**scale))} configurations x {len(seeds)} seeds, {iterations} "
              f"{declared.budget}")
    from sigmascope.viewer import static

    with static.drawing_in_background():  # the pictures are drawn while the report's studies run
        results, written = _run_and_write(recipe, declared, args, seeds, iterations, out, began, scale)
        if log is not None:
            names = _write_scalars(log, [record for _, record in results])
            out.print(f"scalars  {args.log}/  ({len(names)} runs, {log.formats})")
        summary = args.out / "summary.json"
        summarized = recipe.summarize(results)
        write_text(summary, json.dumps(summarized, indent=1))
        out.print(f"wrote {len(written['records'])} run records under {args.out}/")
        for picture in written["pictures"]:
            out.print(f"picture  {picture}")
        out.print(f"summary  {summary}")
        _report(recipe, results, written, args.out, out, began, claim_lines(summarized.get("claims", [])))
    out.print(f"done in {time.perf_counter() - began:.1f} s")
    return 0


def _run_and_write(recipe, declared, args, seeds, iterations, out, began, scale):
    """The recipe's runs and files, with one progress bar (one line per stage in logs)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    columns = (
        TextColumn("{task.description:44s}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
    )
    with Progress(*columns, console=out) as bar:
        task = bar.add_task("starting", total=recipe.work_units(seeds, **scale))

        def progress(message: str, done: int) -> None:
            if message:
                if not out.is_terminal:  # logs get one line per stage instead of a bar
                    out.print(f"  [{time.perf_counter() - began:6.1f} s] {message}")
                bar.update(task, description=message)
            bar.advance(task, done)

        with backend(args) as chosen:
            options = {"backend": chosen} if declared.takes_backend else {}
            results = recipe.run_all(seeds=seeds, iterations=iterations, progress=progress, **options, **scale)
        written = recipe.write(results, args.out, progress=progress)
    return results, written


def _write_scalars(log, records) -> list[str]:
    """Each record's scalars under its ``record_name``; a name that two runs of the recipe share
    (the same landscape, configuration and seed) gets a counter, so neither overwrites the other."""
    from sigmascope.orchestration import record_name
    from sigmascope.scalar_log import write_record

    names: list[str] = []
    for record in records:
        name = base = record_name(record)
        copies = 1
        while name in names:
            copies += 1
            name = f"{base}-{copies}"
        write_record(log, record, name)
        names.append(name)
    return names


def claim_lines(claims: list[dict]) -> list[str]:
    """The paper's claims a recipe checked (its summary's ``claims``), one line each, for the
    report's summary: the verdict (held, not held, undecided at N seeds), and the claim."""
    if not claims:
        return []
    lines = ["", "The paper's claims, as this run checked them (summary.json has the numbers):"]
    for claim in claims:
        where = f" (sigma {claim['sigma']:g})" if "sigma" in claim else ""
        verdict = claim.get("verdict") or ("held" if claim.get("held") else "not held")
        lines.append(f"  {verdict}: {claim['claim']}{where}")
    return lines


def _report(recipe, results, written, folder: Path, out, began, extra_lines=()) -> None:
    """The robustness studies of the recipe's runs, and its HTML report; ``extra_lines`` join
    the report's summary (the paper's claims)."""
    from sigmascope.robustness import report

    out.print(f"  [{time.perf_counter() - began:6.1f} s] robustness studies and the report")
    loaded = [(str(path), record) for path, (_, record) in zip(written["records"], results)]
    elsewhere = getattr(recipe, "REPORT_LANDSCAPE", None)  # a rig's episodes are too dear for the study
    if elsewhere is not None:
        import dataclasses

        from sigmascope import landscapes

        config = landscapes.get(elsewhere).config()
        loaded = [(source, dataclasses.replace(record, landscape=config)) for source, record in loaded]
    built = report.build(loaded, title=recipe.TITLE, **recipe.REPORT)
    if elsewhere is not None:
        built.summary.append(f"The robustness of the final policies is scored on {elsewhere}, not where they were "
                             "trained: perturbing each one on the rig would cost hundreds of episodes.")
    built.summary.extend(extra_lines)
    page = report.write(built, folder / "report.html")
    for line in built.summary:
        out.print(line, markup=False)
    out.print(f"report   {page['html']}  ({page['bytes'] / 1e6:.1f} MB)")
