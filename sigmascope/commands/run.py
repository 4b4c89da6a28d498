"""``sigmascope run``: one optimizer on one landscape, one run record per seed, resumable.

The hyperparameter flags come from the optimizers' declarations (``commands.hyperparameters``);
the runs themselves are ``sigmascope.orchestration``'s, which routes each to its driver (ask/tell,
fused, or policy-gradient for trpo and ppo). ``--out DIR`` gets ``run.json``, the
run's own arguments (``commands.run_common``), so that
``run --resume DIR`` runs the same runs again: finished seeds are skipped, interrupted ones
continue from their checkpoints. There is one run.json per folder, so a run of other arguments
into a folder whose run is unfinished is refused (``_check_shared_out``); a run refused after
its folder was made leaves no empty folder (``removed_if_refused``). run.json may be someone
else's (a shared folder): it is read within bounds and each value checked as its flag would be
(``run_common.read_run_file``, with this parser's actions, ``_flags``).

``--theta FILE`` warm-starts every seed from a policy trained elsewhere (``optimizers.warm_start``):
checked against the landscape before any run, named with its sha256 in run.json and the records,
and kept in ``--out`` (``START_FILE``), from which ``--resume`` starts again.

``--log DIR`` writes each run's per-iteration scalars as CSV (and TensorBoard event files with the
tensorboard extra; ``sigmascope.scalar_log``), streamed while an ask/tell run goes. On a terminal,
ask/tell runs also show a table of their latest iteration under the progress bars.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from sigmascope.commands import hyperparameters, run_progress
from sigmascope.commands.common import (
    UsageError,
    add_backend_flags,
    add_landscape_flags,
    add_trust_flag,
    backend,
    check_output_file,
    parse_seeds,
    point,
    port,
    positive_int,
    removed_if_refused,
    serve,
    trust_named,
    wants_ray,
)
from sigmascope.commands.run_common import (
    RUN_FILE,
    START_FILE,
    chosen_seeds,
    open_outputs,
    read_run_file,
    report_written,
    run_arguments,
)

NAME = "run"
HELP = "run one optimizer on one landscape, one record per seed"
# The run file of 0.2.0 (what its run ids were computed from).
RUN_FILE_0_2 = {"landscape", "optimizer", "sigma", "learning_rate", "momentum", "population", "update", "shaping",
                "weight_decay", "epsilon", "scheme", "alpha", "beta", "subspace", "radius", "order", "gamma",
                "truncation", "diagonal", "mean_learning_rate", "elite_candidates", "elite_episodes", "iterations",
                "population_every", "mean_every", "seed", "seeds"}
LIVE_WAIT = 10.0  # s the live view waits for a browser before the runs start


def add_arguments(parser) -> None:
    add_landscape_flags(parser, "; required unless --resume")
    parser.add_argument("--optimizer", help="optimizer name (see `sigmascope list`; trpo and ppo train on episodic "
                                            "landscapes); required unless --resume")
    parser.add_argument("--iterations", type=positive_int, default=1000, help="iterations (default 1000)")
    parser.add_argument("--theta", type=Path, metavar="FILE",
                        help="warm start: every seed starts from this policy trained elsewhere (a .npy vector of the "
                             "landscape's dimension, an .npz holding theta, or a run record's final mean): an ES's "
                             "first mean (CMA-ES's mean, the GA's first generation around it), trpo/ppo's policy mean "
                             "network (their log-std starts at 0, as without --theta); the records name the file "
                             "and its sha256 and keep theta, and --resume starts from the same theta")
    parser.set_defaults(theta_sha256=None)  # the --theta file's, kept in run.json
    hyperparameters.add_flags(parser, hyperparameters.flags())
    parser.add_argument("--population-every", type=int, default=0, metavar="K",
                        help="keep the population of every K-th iteration in the record (0: none)")
    parser.add_argument("--mean-every", type=positive_int, default=1, metavar="K",
                        help="keep the mean of every K-th iteration only (for many parameters)")
    seeds = parser.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=int, help="one seed (default 0)")
    seeds.add_argument("--seeds", type=parse_seeds, help="several seeds: 0-9 or 0,2,5-7")
    parser.add_argument("--out", type=Path, help="folder for the run records (and run.json, checkpoints/)")
    parser.add_argument("--resume", type=Path, metavar="DIR",
                        help="continue the runs of an earlier `run --out DIR` from their checkpoints")
    add_trust_flag(parser)
    parser.add_argument("--checkpoint-every", type=positive_int, default=20, metavar="N",
                        help="ask/tell and trpo/ppo runs: a checkpoint every N iterations, and on Ctrl-C "
                             "(default 20)")
    add_backend_flags(parser)
    parser.add_argument("--log", type=Path, metavar="DIR",
                        help="also write each run's per-iteration scalars to DIR: <run>.csv, and TensorBoard event "
                             "files in <run>/ with the tensorboard extra (ask/tell runs: live)")
    parser.add_argument("--rerun", type=Path, metavar="FILE.rrd", help="also write the runs as a rerun recording")
    parser.add_argument("--view", action="store_true",
                        help="stream the runs into the browser viewer while they run (2-D landscapes), then serve them")
    parser.add_argument("--view-port", type=port, default=8080, help="the viewer's port (default 8080)")
    parser.add_argument("--view-host", default="127.0.0.1", help="the viewer's interface (default 127.0.0.1)")


def extras(args) -> list[str]:
    return ["viewer"] * bool(args.view) + ["rerun"] * bool(args.rerun) + ["ray"] * wants_ray(args)


def _resumed(args):
    """``args`` with the runs' own arguments read from --resume DIR's run.json; the backend and
    the checkpoint interval may change (the records do not depend on them)."""
    if args.resume is None:
        if not args.landscape or not args.optimizer or args.out is None:
            raise UsageError("run needs --landscape, --optimizer and --out (or --resume DIR)")
        return args
    given = [flag for flag in ("--landscape", "--landscape-args", "--optimizer", "--out", "--theta")
             if getattr(args, flag[2:].replace("-", "_")) is not None]
    if given:
        raise UsageError(f"--resume takes the runs from {args.resume / RUN_FILE}; drop {', '.join(given)}")
    try:
        saved = read_run_file(args.resume, _flags())
    except FileNotFoundError:
        raise UsageError(f"{args.resume} holds no {RUN_FILE}: not the --out of a `sigmascope run`") from None
    _check_trusted(saved["landscape"], args)
    vars(args).update(saved, out=args.resume)
    return args


def _flags() -> dict[str, argparse.Action]:
    """The ``run`` parser's actions by dest: how each value of a run.json is checked."""
    parser = argparse.ArgumentParser(add_help=False)
    add_arguments(parser)
    return {action.dest: action for action in parser._actions}


def _check_trusted(spec, args) -> None:
    """run.json is a file, and a file never names code for us to import: a ``module:attribute``
    landscape in it is resumed only if the user names it again (``--trust``)."""
    from sigmascope.landscapes import references

    if not isinstance(spec, str):
        raise UsageError(f"{args.resume / RUN_FILE} names no landscape")
    trust_named(args)
    if not references.trusted(spec):
        raise UsageError(f"{args.resume / RUN_FILE} names the landscape {spec!r}, code to import; sigmascope imports "
                         f"code only when you name it: if you trust it, add --trust {spec}")


def _plan(args, start=None):
    """The run plan the (resumed) arguments describe, checked before any work; ``start``: its
    warm start (``_warm_start``)."""
    from sigmascope import optimizers
    from sigmascope.orchestration import RunPlan

    optimizer_class = optimizers.resolve(args.optimizer)
    optimizer = optimizer_class(**hyperparameters.chosen(args, optimizer_class, hyperparameters.flags()))
    seeds = chosen_seeds(args)
    if any(not 0 <= s < 2**32 for s in seeds):
        raise UsageError("seeds must be integers in [0, 2^32)")
    if args.population_every < 0:
        raise UsageError("--population-every must be >= 0")
    if args.view and args.resume:
        raise UsageError("--view streams fresh runs; resume without it, then `sigmascope view` the records")
    return RunPlan(landscape=args.landscape, landscape_args=args.landscape_args, optimizer=optimizer,
                   seeds=tuple(seeds), iterations=args.iterations,
                   out=args.out, run_id=_run_id(run_arguments(args)), population_every=args.population_every,
                   mean_every=args.mean_every, checkpoint_every=args.checkpoint_every, start=start)


def _run_id(arguments: dict) -> str:
    """The id that names a run's checkpoints, from its run.json arguments: not its seeds, and
    arguments that 0.2.0 did not have count only when given, so that runs begun by 0.2.0 still
    find their checkpoints."""
    from sigmascope.orchestration import run_id

    return run_id({k: v for k, v in arguments.items()
                   if k not in ("seed", "seeds") and (k in RUN_FILE_0_2 or v is not None)})


def _check_shared_out(args) -> None:
    """One run.json per --out, so that ``--resume`` knows which runs to continue: a run into a
    folder whose run.json names another run that is not finished (its checkpoints are there) is
    refused, instead of taking its place and orphaning its checkpoints. Runs of other arguments
    into a folder whose runs are finished (records for a report, side by side) stay allowed, and
    so does running the same runs again."""
    saved_file = args.out / RUN_FILE
    if not saved_file.is_file() or not any((args.out / "checkpoints").glob("*.ckpt.npz")):
        return
    try:
        saved = read_run_file(args.out, _flags())
    except (OSError, UsageError):
        return  # not a run file this version reads: no run of ours to continue
    if saved == json.loads(json.dumps(run_arguments(args))):  # as JSON: tuples are lists there
        return
    unfinished = sorted((args.out / "checkpoints").glob(f"{_run_id(saved)}-seed*.ckpt.npz"))
    if unfinished:
        raise UsageError(f"--out {args.out} holds an unfinished run of other arguments ({saved_file}, "
                         f"{len(unfinished)} checkpoint(s)); use another --out, or continue that one with "
                         f"`sigmascope run --resume {args.out}`")


def run(args) -> int:
    args = _resumed(args)
    if args.rerun is not None:
        check_output_file(args.rerun, flag="--rerun", example="runs.rrd")
    # A run refused once its folders are made (an optimizer that refuses the landscape midway)
    # leaves none of them behind, unless it wrote something to keep.
    with removed_if_refused(args.out, (RUN_FILE, START_FILE)), removed_if_refused(args.log):
        return _runs(args)


def _runs(args) -> int:
    """The runs of ``run`` (ask/tell, fused or policy-gradient: ``orchestration`` picks the
    driver): everything is checked before --out is made."""
    from sigmascope import landscapes, orchestration
    from sigmascope.optimizers.run_setup import check_surrogates

    landscape = landscapes.get(args.landscape, args.landscape_args)
    start = _warm_start(args, landscape.dimension)
    if args.resume is None:
        _check_shared_out(args)  # once the warm start's sha256 is known: it is part of the run
    plan = _plan(args, start)
    check_surrogates(plan.optimizer, [landscape])
    hyperparameters.check_batch(plan.optimizer, landscape.dimension,
                                f" (from {args.resume / RUN_FILE})" if args.resume else "")
    if orchestration.trains_policy(plan.optimizer):
        _check_trainable(args, plan, landscape)
    if args.view:
        _check_viewable(landscape)
    log = open_outputs(args, start)
    done = orchestration.finished_seeds(plan, landscape) if args.resume else set()
    todo = [seed for seed in plan.seeds if seed not in done]
    if done:
        print(f"resuming: {len(done)} of {len(plan.seeds)} run(s) already finished")
    began, records, live_port = time.perf_counter(), [], None

    def finished(record, path):
        records.append(record)
        print(f"{path}  final fitness {record.final_fitness:.6g}  expected {record.final_expected_fitness:.6g}"
              f"  at {point(record.final_mean)}")
        stopped = record.run.get("stopped")
        if stopped:  # the optimizer's own criteria (CMA-ES's pycma) ended it before its budget
            print(f"  stopped at iteration {record.iterations} of {plan.iterations}: {_criteria(stopped)}")
        for event in record.run.get("backend", {}).get("events", []):
            print(f"  iteration {event['iteration']}: {event['event']}")

    with backend(args) as chosen:
        if not todo:
            print("every run is finished already")
        elif args.view:
            live_port = _run_live(args, plan, landscape, todo, chosen, finished, log)
        else:
            run_progress.execute(plan, todo, chosen, finished, landscape, log)
    report_written(args, records, began, log)
    if args.view:  # the runs are over: their whole timelines, until Ctrl-C
        from sigmascope.viewer.server import view_runs

        # On the live view's port, so that the open page reconnects to it.
        return serve(view_runs([(str(r.seed), r) for r in records], host=args.view_host, port=live_port))
    return 0


def _warm_start(args, dimension: int):
    """The ``--theta`` warm start (``optimizers.warm_start.WarmStart``), or None: a fresh run's
    read from its file (checked against the landscape's ``dimension`` before its data is read,
    then for finite values), a resumed run's from the theta its first run kept in --out."""
    from sigmascope.optimizers import warm_start

    if args.theta is None:
        return None
    if args.resume is None:
        start = warm_start.load(args.theta, dimension)
        args.theta_sha256 = start.sha256
        return start
    from sigmascope.optimizers.point import load_point

    kept = args.resume / START_FILE
    if not kept.is_file():
        raise UsageError(f"{args.resume / RUN_FILE} names the warm start {args.theta}, but {kept}, its theta, "
                         "is missing")
    theta, _ = load_point(kept, dimension)
    return warm_start.WarmStart(theta, Path(args.theta).name, args.theta_sha256)


def _criteria(stopped: dict) -> str:
    """pycma's criteria that fired, for people: "tolfun 1e-11", "tolstagnation 141"."""
    def shown(value) -> str:
        return f"{value:g}" if isinstance(value, (int, float)) and not isinstance(value, bool) else str(value)

    return ", ".join(f"{name} {shown(value)}" for name, value in stopped.items())


def _check_trainable(args, plan, landscape) -> None:
    """A policy-gradient method needs an episodic landscape, and has no population to keep or
    stream: one line, before any work."""
    from sigmascope.optimizers.policy_gradient.train import rollouts_for

    given = [flag for flag, value in (("--population-every", args.population_every), ("--view", args.view)) if value]
    if given:
        raise UsageError(f"{', '.join(given)} does not apply to {plan.optimizer.name}, which trains one policy from "
                         "batches of transitions, not a population (`sigmascope view` replays its records)")
    rollouts_for(landscape, plan.optimizer.environments)


def _check_viewable(landscape) -> None:
    if landscape.dimension != 2 or landscape.box is None:
        raise UsageError(f"--view streams runs on 2-D landscapes; {landscape.name} is not one "
                         "(run without it; `sigmascope view` replays the records of MuJoCo tasks)")


def _run_live(args, plan, landscape, seeds, chosen, finished, log=None) -> int:
    """The runs one after another through the ask/tell runner, each iteration sent to the
    browser; the port the viewer listened on."""
    from sigmascope import optimizers, orchestration
    from sigmascope.scalar_log import finish
    from sigmascope.viewer.live_view import LiveView
    from sigmascope.viewer.server import start

    _check_viewable(landscape)
    server = start(args.view_host, args.view_port)
    port = server.get_port()
    try:
        live = LiveView(server, landscape)
        print(f"sigmascope viewer: http://{args.view_host}:{port}  (live; waiting up to "
              f"{LIVE_WAIT:.0f} s for a browser)", flush=True)
        deadline = time.monotonic() + LIVE_WAIT
        while not server.get_clients() and time.monotonic() < deadline:
            time.sleep(0.1)
        for seed in seeds:
            live.begin(f"seed {seed}")
            stream = log.run(orchestration.planned_name(plan, landscape, seed)) if log is not None else None
            try:
                record = optimizers.run(plan.optimizer, landscape, plan.iterations, seed=seed, start=plan.start,
                                        population_every=plan.population_every, mean_every=plan.mean_every,
                                        watch=orchestration.watching(live, stream), backend=chosen)
            finally:
                if stream is not None:
                    stream.close()
            finish(stream, record, orchestration.record_name(record))
            live.end()
            finished(record, orchestration.save(plan, record))
    finally:
        server.stop()  # the port goes to the viewer of the finished runs
    return port
