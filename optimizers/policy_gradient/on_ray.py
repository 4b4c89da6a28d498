"""Policy-gradient runs on Ray: the seeds of a ``sigmascope run --optimizer trpo|ppo --backend
ray`` trained in parallel, one Ray task of one CPU per seed.

An evolution strategy spreads one generation's episodes over the workers (``ray_backend``); a
policy-gradient update needs its whole batch in one place, and its batches are small (1024 or
2048 transitions), so here the unit of work is a seed's whole run. Each task rebuilds the
landscape from its ``rebuild`` factory (the registry's, for a named landscape), sets the
landscape's threads to 1 (a task is one CPU) and calls ``train.train``; the record it returns
is the local run's, bit for bit (training is deterministic by seed, and the episode batches do
not depend on the thread count). A task whose worker process dies is run again by Ray (up to
``RETRIES`` times); a task that raises stops the whole run with its error. The backend's own
evaluation actors, if an ES run left some, are ended first: they hold the CPUs the tasks need.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator

from sigmascope.landscapes.base import Landscape, LandscapeError
from sigmascope.optimizers.base import OptimizerError
from sigmascope.optimizers.ray_backend import ACTOR_START_TIMEOUT, RayUnavailable
from sigmascope.optimizers.records import RunRecord

RETRIES = 3  # a seed whose worker died is trained again this many times at most


def _train_one(rebuild, method, iterations: int, seed: int, x64: bool, options: dict) -> RunRecord:
    """One seed's run, in a Ray worker."""
    os.environ["SIGMASCOPE_THREADS"] = "1"  # the task is one CPU: a landscape's own threads must not oversubscribe it
    import jax

    jax.config.update("jax_enable_x64", bool(x64))
    from sigmascope.optimizers.policy_gradient.train import train

    return train(method, rebuild(), iterations, seed=seed, **options)


def _wait_for_a_free_cpu(ray, timeout: float = ACTOR_START_TIMEOUT) -> None:
    """Return once Ray has a CPU free (killed actors give theirs back within moments), or raise
    ``RayUnavailable`` rather than leave the tasks waiting for ever."""
    deadline = time.monotonic() + timeout
    while ray.available_resources().get("CPU", 0) < 1:
        if time.monotonic() > deadline:
            raise RayUnavailable(f"Ray has no free CPU for a training task after {timeout:g} s "
                                 f"({ray.cluster_resources().get('CPU', 0):g} in all, every one taken)")
        time.sleep(0.1)


def train_seeds(backend, method, landscape: Landscape, iterations: int, seeds, **options) -> Iterator[RunRecord]:
    """The records of ``method`` (a ``methods.TRPO`` or ``PPO``, or its name) on ``landscape`` for
    each of ``seeds``, trained on the Ray of ``backend`` (a ``RayBackend``), yielded in the order of
    ``seeds`` as they finish; ``options`` go to ``train`` (settings, environments, stop_at, ...)."""
    import jax

    from sigmascope.optimizers.policy_gradient.methods import method as chosen_method
    from sigmascope.optimizers.ray_backend import _ray

    if landscape.rebuild is None:
        raise LandscapeError(f"landscape {landscape.name!r} cannot be rebuilt on a worker; take it from the registry "
                             "(landscapes.get) or give it a `rebuild` factory")
    method = chosen_method(method)
    ray = _ray()
    backend.release_workers()  # the evaluation actors hold their CPUs; a seed task needs one
    _wait_for_a_free_cpu(ray)
    remote = ray.remote(num_cpus=1, max_retries=RETRIES)(_train_one)
    x64 = bool(jax.config.read("jax_enable_x64"))
    tasks = [remote.remote(landscape.rebuild, method, iterations, int(seed), x64, options) for seed in seeds]
    try:
        for seed, task in zip(seeds, tasks):
            try:
                yield ray.get(task)
            except ray.exceptions.RayTaskError as error:
                cause = error.cause if isinstance(error.cause, Exception) else error
                raise OptimizerError(f"{method.name} seed {seed} failed on its Ray worker: {cause}") from None
            except ray.exceptions.WorkerCrashedError:
                raise OptimizerError(f"{method.name} seed {seed}: its Ray worker died {RETRIES + 1} times") from None
    finally:
        for task in tasks:  # a stopped run leaves no seed training
            ray.cancel(task, force=True)
