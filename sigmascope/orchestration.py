"""Runs of one optimizer on one landscape over several seeds, into one folder: what ``sigmascope
run`` does, as a library (the command only parses flags and prints).

- ``RunPlan``: the landscape (by registered name, so each ask/tell run gets a fresh one: a
  stateful landscape's state is the run's own), the optimizer, the seeds, the budget, the
  folder, ``run_id``, a short hash of the run's arguments that names its checkpoints, and
  ``start``, a warm start every seed begins from (its records' names and ``finished_seeds`` tell
  it from a cold run);
- ``finished_seeds``: the seeds whose record of this very run (every hyperparameter, the
  budget) is already in the folder, which a resumed run skips;
- ``execute``: the other seeds, routed to one of three drivers. A policy-gradient method (trpo,
  ppo): one training run per seed (``optimizers.train``; on Ray, one task per seed), checkpointed
  as an ask/tell run is. Pure JAX on both sides and local evaluation: one fused call of all
  seeds (seconds, no checkpoints). Otherwise one ask/tell run per seed, checkpointed to
  ``checkpoint_path`` every ``checkpoint_every`` iterations and on Ctrl-C, so that running the
  same plan again resumes it;
- ``save``: a record under ``record_name``, and its checkpoint removed;
- with a ``scalar_log.ScalarLog``, each run's per-iteration scalars under its record's name:
  streamed as an ask/tell run goes (a resumed one rewrites its rows from its checkpoint), written
  from the records when a fused call returns.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import re
from collections.abc import Callable
from pathlib import Path

from sigmascope.optimizers.base import Optimizer
from sigmascope.optimizers.records import RecordError, RunRecord, find_records


@dataclasses.dataclass(frozen=True)
class RunPlan:
    landscape: str  # a spec: a built-in name or a reference (landscapes.get)
    optimizer: Optimizer
    seeds: tuple[int, ...]
    iterations: int
    out: Path
    run_id: str  # names the checkpoints: another run into the same folder never takes them
    population_every: int = 0
    mean_every: int = 1
    checkpoint_every: int = 20
    landscape_args: dict | None = None  # the arguments of a referenced landscape
    start: object = None  # an optimizers.warm_start.WarmStart: every seed starts from it (`run --theta`)


def run_id(arguments: dict) -> str:
    """A short hash of a run's arguments (seeds excluded: each seed has its own checkpoint)."""
    return hashlib.sha256(json.dumps(arguments, sort_keys=True).encode()).hexdigest()[:8]


def checkpoint_path(plan: RunPlan, seed: int) -> Path:
    """``OUT/checkpoints/<run id>-seed<S>.ckpt.npz``."""
    return plan.out / "checkpoints" / f"{plan.run_id}-seed{seed}.ckpt.npz"


def record_name(record: RunRecord) -> str:
    """e.g. donut_openai-es_sigma0.16_lr0.005_3fa2c1_seed0: readable knobs, then a short hash
    of the whole configuration, so different runs never overwrite each other in one folder
    (and re-running the same configuration and seed replaces its record)."""
    return _name(record.landscape, record.optimizer, record.seed, record.run.get("warm_start"))


def planned_name(plan: RunPlan, landscape, seed: int) -> str:
    """The ``record_name`` the plan's run of ``seed`` on ``landscape`` will have, before it runs
    (the optimizer's config as ``finished_seeds`` compares it)."""
    from sigmascope.optimizers.run_setup import landscape_for, optimizer_config

    optimizer = plan.optimizer.for_landscape(landscape)
    if not trains_policy(optimizer):
        landscape = landscape_for(optimizer, landscape)  # as the ask/tell driver will run it
    config = optimizer_config(optimizer, landscape, plan.iterations, {})
    return _name(landscape.config(), config, seed, _warm(plan))


def _warm(plan: RunPlan) -> dict | None:
    """What the plan's records say of its warm start (``run["warm_start"]``), or None."""
    return None if plan.start is None else plan.start.described()["warm_start"]


def _name(landscape_config: dict, config: dict, seed: int, warm: dict | None = None) -> str:
    parts = [_file_safe(landscape_config["name"]), config["name"]]
    if config.get("sigma") is not None:
        parts.append(f"sigma{config['sigma']:g}")
    if config.get("learning_rate") is not None:
        parts.append(f"lr{config['learning_rate']:g}")
    if config.get("momentum"):
        parts.append(f"momentum{config['momentum']:g}")
    # A warm start's file is part of what was run (a cold run's name is what it always was).
    described = json.dumps([landscape_config, config] + ([warm["sha256"]] if warm else []), sort_keys=True)
    parts.append(hashlib.sha256(described.encode()).hexdigest()[:6])
    return "_".join(parts + [f"seed{seed}"])


def _file_safe(name: str) -> str:
    """A landscape's name as part of a file name (gym:CartPole-v1 -> gym-CartPole-v1)."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", name)


def finished_seeds(plan: RunPlan, landscape) -> set[int]:
    """Seeds whose record of this very run on ``landscape`` is in the folder (unreadable files
    are not). A record holds the optimizer's config as it ran, with the population size its
    dimension gave (``run_setup.optimizer_config``), which is what is compared."""
    from sigmascope.optimizers.run_setup import optimizer_config

    name = landscape.name
    wanted = optimizer_config(plan.optimizer.for_landscape(landscape), landscape, plan.iterations, {})
    done = set()
    for path in find_records([plan.out]):
        try:
            record = RunRecord.load(path)
        except RecordError:
            continue
        # The same start: cold both, or warm from the same file's contents.
        same_start = (record.run.get("warm_start") or {}).get("sha256") == getattr(plan.start, "sha256", None)
        if record.landscape["name"] == name and same_start and all(record.optimizer.get(k) == v
                                                                    for k, v in wanted.items()):
            done.add(record.seed)
    return done


def save(plan: RunPlan, record: RunRecord) -> Path:
    """Write the record; its checkpoint has served (the folder goes with its last checkpoint)."""
    path = record.save(plan.out / record_name(record))
    checkpoint = checkpoint_path(plan, record.seed)
    checkpoint.unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        checkpoint.parent.rmdir()
    return path


def fusable(landscape, optimizer: Optimizer, backend) -> bool:
    """Pure JAX on both sides and local evaluation: one compiled call."""
    return landscape.pure_jax and optimizer.jittable and backend.name == "local"


def trains_policy(optimizer) -> bool:
    """A policy-gradient method (trpo, ppo), which its own driver trains (``optimizers.train``)."""
    from sigmascope.optimizers.policy_gradient.methods import PolicyGradient

    return isinstance(optimizer, PolicyGradient)


class Reporter:
    """What ``execute`` tells whoever watches (the command line draws bars); by default nothing."""

    def fused(self, seeds: list[int]):
        """A context around the one compiled call of ``seeds``; what it gives (``as``) is the
        call's ``progress(done, total)``, or None."""
        return contextlib.nullcontext()

    def seed(self, seed: int) -> Callable[[int, int], None] | None:
        """The ``progress(done, total)`` of an ask/tell run of ``seed``."""
        return None

    def watch(self, seed: int) -> Callable | None:
        """The ``watch(optimizers.loop.Iteration)`` of an ask/tell run of ``seed``."""
        return None


def watching(*watchers: Callable | None) -> Callable | None:
    """One ``watch`` that calls each of ``watchers`` that is not None (None if none is)."""
    chosen = [w for w in watchers if w is not None]
    if len(chosen) <= 1:
        return chosen[0] if chosen else None

    def each(iteration) -> None:
        for watcher in chosen:
            watcher(iteration)

    return each


def execute(plan: RunPlan, seeds: list[int], backend, on_record: Callable[[RunRecord, Path], None],
            reporter: Reporter | None = None, log=None) -> None:
    """Run ``seeds`` of the plan; ``on_record(record, path)`` after each is saved. A Ctrl-C in an
    ask/tell run leaves its checkpoint and propagates. ``log`` (a ``scalar_log.ScalarLog``)
    gets each run's scalars."""
    from sigmascope import landscapes, optimizers, scalar_log

    reporter = reporter or Reporter()
    landscape = landscapes.get(plan.landscape, plan.landscape_args)
    if trains_policy(plan.optimizer) and backend.name == "ray":
        _trained_on_ray(plan, landscape, seeds, backend, on_record, log)
        return
    if fusable(landscape, plan.optimizer, backend):
        with reporter.fused(seeds) as progress:
            records = optimizers.run_fused(plan.optimizer, landscape, plan.iterations, seeds=seeds,
                                           starts=plan.start, population_every=plan.population_every,
                                           mean_every=plan.mean_every, progress=progress)
        _keep(plan, records, on_record, log)
        return
    for seed in seeds:
        fresh = landscapes.get(plan.landscape, plan.landscape_args)  # a stateful landscape's state is the run's own
        stream = log.run(planned_name(plan, fresh, seed), checkpoint_path(plan, seed)) if log is not None else None
        try:
            record = _one_run(plan, fresh, seed, backend, reporter, stream)
        finally:
            if stream is not None:
                stream.close()
        scalar_log.finish(stream, record, record_name(record))
        on_record(record, save(plan, record))


def _one_run(plan: RunPlan, landscape, seed: int, backend, reporter: Reporter, stream) -> RunRecord:
    """One seed's run by its driver: policy-gradient training, or ask/tell."""
    from sigmascope import optimizers

    common = {"seed": seed, "mean_every": plan.mean_every, "progress": reporter.seed(seed),
              "watch": watching(reporter.watch(seed), stream), "checkpoint": checkpoint_path(plan, seed),
              "checkpoint_every": plan.checkpoint_every, "start": plan.start}
    if trains_policy(plan.optimizer):
        return optimizers.train(plan.optimizer, landscape, plan.iterations, **common)
    return optimizers.run(plan.optimizer, landscape, plan.iterations, population_every=plan.population_every,
                          backend=backend, **common)


def _trained_on_ray(plan: RunPlan, landscape, seeds, backend, on_record, log) -> None:
    """A policy-gradient method's seeds as Ray tasks, one each (not checkpointed: a task is a
    whole run), to the records a local run writes."""
    from sigmascope.optimizers.policy_gradient.on_ray import train_seeds

    _keep(plan, train_seeds(backend, plan.optimizer, landscape, plan.iterations, seeds, mean_every=plan.mean_every,
                            start=plan.start), on_record, log)


def _keep(plan: RunPlan, records, on_record, log) -> None:
    """Save each of ``records`` that came back whole (not streamed), with its scalars."""
    from sigmascope import scalar_log

    for record in records:
        path = save(plan, record)
        if log is not None:
            scalar_log.write_record(log, record, record_name(record))
        on_record(record, path)
