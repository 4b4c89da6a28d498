"""``sigmascope run --optimizer trpo|ppo``: a policy-gradient baseline on an episodic landscape
(``jax:`` and ``gym:`` tasks, the humanoid), one ordinary run record per seed
(``optimizers.policy_gradient.train``).

The methods run with OpenAI baselines' MuJoCo settings; the evolution strategies'
hyperparameter flags, ``--population-every``, ``--mean-every``, ``--view`` and ``--resume``
do not apply (the runs are not checkpointed: a stopped one is run again) and are refused with
one line. ``--log`` writes each record's scalars, ``--rerun`` a recording, as for ES runs.
``--backend ray`` (``--workers``, ``--address``) trains the seeds in parallel, one Ray task per
seed (``optimizers.policy_gradient.on_ray``), to the records a local run writes.
"""

from __future__ import annotations

import time

from sigmascope.commands import hyperparameters
from sigmascope.commands.common import UsageError, backend, console, point, progress_bars, wants_ray
from sigmascope.commands.run_common import chosen_seeds, open_outputs, report_written

METHODS = {"trpo": "TRPO (Schulman et al. 2015) as OpenAI baselines' trpo_mpi runs it on MuJoCo",
           "ppo": "PPO (Schulman et al. 2017), clipped objective, as OpenAI baselines' ppo2"}


def _refuse_what_does_not_apply(args) -> None:
    given = [flag.flag for flag in hyperparameters.flags().values() if getattr(args, flag.dest) is not None]
    given += [flag for flag, value in (("--population-every", args.population_every), ("--view", args.view),
                                       ("--mean-every", args.mean_every != 1)) if value]
    if given:
        raise UsageError(f"{', '.join(given)} does not apply to {args.optimizer}, which runs with baselines' "
                         "settings; it takes --landscape, --landscape-args, --iterations, --seed(s), --out, --log, "
                         "--rerun, --backend")


def run(args) -> int:
    """Every seed of ``args.optimizer`` on ``args.landscape``; records under ``args.out``."""
    from sigmascope import landscapes, scalar_log
    from sigmascope.optimizers.policy_gradient.train import ENVIRONMENTS, rollouts_for, train
    from sigmascope.orchestration import record_name

    if args.resume is not None:
        raise UsageError(f"{args.optimizer} runs are not checkpointed, so there is nothing to resume: run them again")
    if not args.landscape or args.out is None:
        raise UsageError("run needs --landscape, --optimizer and --out")
    _refuse_what_does_not_apply(args)
    landscape = landscapes.get(args.landscape, args.landscape_args)
    rollouts_for(landscape, ENVIRONMENTS)  # not episodic: one line, before any work
    seeds = chosen_seeds(args)
    log = open_outputs(args)
    out, records, began = console(), [], time.perf_counter()

    def keep(record) -> None:
        path = record.save(args.out / record_name(record))
        if log is not None:
            scalar_log.write_record(log, record, record_name(record))
        records.append(record)
        out.print(f"{path}  final fitness {record.final_fitness:.6g}  "
                  f"after {record.run['env_steps'][-1]} environment steps  at {point(record.final_mean)}")

    if wants_ray(args):
        from sigmascope.optimizers.policy_gradient.on_ray import train_seeds

        with backend(args) as ray_backend:
            out.print(f"training {len(seeds)} seed(s) on Ray, one task each ({ray_backend.workers} workers)")
            for record in train_seeds(ray_backend, args.optimizer, landscape, args.iterations, seeds):
                keep(record)
    else:
        with progress_bars(out) as bars:
            for seed in seeds:
                task = bars.add_task(f"{args.optimizer} seed {seed}", total=args.iterations)
                keep(train(args.optimizer, landscapes.get(args.landscape, args.landscape_args), args.iterations,
                           seed=seed, progress=lambda done, total, task=task: bars.update(task, completed=done)))
    report_written(args, records, began)  # no "scalars of N run(s)" line: ES runs print it, these never have
    return 0
