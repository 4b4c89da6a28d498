"""The Ray backend: a population evaluated by Ray actors, as Salimans et al. (2017), Algorithm 2.

- Every actor holds its own copy of the landscape (built by the landscape's ``rebuild``, e.g.
  the registry by name) and the shared noise table, placed once in Ray's object store.
- Each generation the driver puts the mean in the object store once (``ray.put``); every task
  then carries only the positions it evaluates: for OpenES's candidates the noise-table offsets
  and signs (a few bytes per candidate), for any other optimizer's (CMA-ES, DGS-ES's quadrature
  points, Guided-ES's subspace draws) a reference to the candidates, also put once.
- An actor returns the fitness of its positions (one float each) and, for a stateful landscape,
  what it learnt from them (the humanoid's observation sums, fixed size): ``Parts``.
- The batch is cut into a few more parts than actors, handed out as actors finish (episodes
  take unequal times), and put back in batch order, so the fitness is the local backend's bit
  for bit.

Faults: an actor that dies (its process killed, a node lost) is replaced by a fresh one and its
part is evaluated again; the event goes into the run record (``run["backend"]["events"]``). A
landscape that raises gives an ``EvaluationError`` naming the candidate, raised in the driver.

Ray itself: with no address a local Ray is started for the backend (``workers`` CPUs, no
dashboard) and shut down when the backend closes; with ``address`` (``"auto"``, or a head
node's ``host:port``) it joins a running cluster and leaves it running (docs/ray.md).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import pickle
import sys
import warnings
from typing import Any

import numpy as np

from sigmascope.landscapes.base import Landscape, LandscapeError
from sigmascope.optimizers.backends import (
    Backend,
    EvaluationError,
    Evaluator,
    compiled_batch,
    evaluate_part,
    member,
)
from sigmascope.util.extras import require

PARTS_PER_WORKER = 2  # parts per actor and generation: balances unequal episodes, costs a task each
ACTOR_START_TIMEOUT = 120.0  # s for the actors to start (a landscape's model loaded, JAX imported)
MAX_REPLACEMENTS = 8  # dead actors replaced per generation before the run gives up


class RayUnavailable(LandscapeError):
    """Ray is not installed or cannot start (a usage error: the message says what to do)."""


def _ray():
    require("ray")
    import ray

    return ray


def _loopback_only(on: bool = True) -> None:
    """Make a local Ray listen on 127.0.0.1 only (``on``), or let Ray decide again. Ray binds its
    servers (GCS, raylet, every worker's gRPC server) to the node's address on all interfaces, and
    has no option to bind them to loopback; but a node that is not part of a cluster takes
    127.0.0.1 as its address, and Ray decides that by ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER`` (read
    when Ray is imported, and inherited by the processes it starts). tests/test_ray_backend.py
    checks every listener."""
    if on:
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    else:
        os.environ.pop("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", None)
    if "ray" in sys.modules:
        from ray._private import ray_constants

        ray_constants.ENABLE_RAY_CLUSTER = not on  # Linux's default: a node may join a cluster


class _Worker:
    """One actor: a landscape, the noise table, and the function that rebuilds candidates."""

    def __init__(self, rebuild, table, x64: bool, threads: int):
        # Each actor is one CPU: a landscape's own thread pool (MuJoCo's) must not oversubscribe it.
        os.environ["SIGMASCOPE_THREADS"] = str(threads)
        import jax

        jax.config.update("jax_enable_x64", bool(x64))
        self.landscape = rebuild()
        self.parts = self.landscape.parts()
        self.table = table  # read-only, shared with the other actors on this node

    def pid(self) -> int:
        return os.getpid()

    def _candidates(self, mean, sigma, starts, signs) -> np.ndarray:
        """OpenES's candidates from their noise-table offsets and signs, bit for bit."""
        from sigmascope.optimizers import noise

        eps = np.stack([self.table[s:s + mean.shape[0]] for s in starts]).astype(mean.dtype) * signs[:, None]
        return np.array(noise.perturbed(mean, sigma, eps))  # a writable copy

    def evaluate_draws(self, mean, sigma, starts, signs, first, context):
        """Positions ``first ..``: the mean where ``signs`` is 0, else OpenES's candidate."""
        thetas = self._candidates(mean, sigma, starts, signs)
        thetas[signs == 0] = mean
        return evaluate_part(self.parts, context, thetas, first)

    def evaluate_compiled(self, mean, candidates, sigma, starts, signs, key_data, t):
        """A pure-JAX landscape's whole batch, by the local backend's compiled program."""
        import jax

        if candidates is None:
            candidates = self._candidates(mean, sigma, starts, signs)
        key = jax.random.wrap_key_data(key_data)
        at_mean, fitness = compiled_batch(self.landscape.fitness_fn, key, mean, candidates, t)
        return np.concatenate([np.asarray(at_mean)[None], np.asarray(fitness)]), None

    def evaluate_thetas(self, batch, low, high, context):
        return evaluate_part(self.parts, context, batch[low:high], low)


class RayBackend(Backend):
    """Evaluation on Ray actors. ``address`` None starts a local Ray of ``workers`` CPUs; else
    joins that cluster. ``workers`` (default: the CPUs Ray has) actors of one CPU each."""

    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None,
                 parts_per_worker: int = PARTS_PER_WORKER):
        if workers is not None and (not isinstance(workers, int) or workers < 1):
            raise LandscapeError(f"workers must be an integer >= 1, got {workers!r}")
        self.address, self.parts_per_worker = address, parts_per_worker
        self._pool: tuple[Any, list] | None = None  # (what it was built for, actors)
        self._wanted = None  # (rebuild, noise table ref, x64): what new actors are built with
        self._tables: dict[int, Any] = {}
        self.started = "ray" not in sys.modules or not sys.modules["ray"].is_initialized()
        if self.started and address is None:
            _loopback_only()  # before Ray is imported, where it can be
        ray = _ray()
        if self.started:
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            options = {"include_dashboard": False, "log_to_driver": False, "configure_logging": False}
            try:
                with warnings.catch_warnings():  # Ray starts its servers by fork and exec: no JAX state is shared
                    warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
                    if address is None:
                        ray.init(address="local", num_cpus=workers or os.cpu_count() or 1, **options)
                    else:
                        ray.init(address=address, **options)
            except (ConnectionError, ValueError, RuntimeError) as error:
                raise RayUnavailable(f"cannot start or reach Ray at {address or 'a local instance'}: {error}") from None
        self.workers = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))

    def evaluator(self, landscape: Landscape, eval_key, optimizer) -> Evaluator:
        if landscape.rebuild is None:
            raise LandscapeError(f"landscape {landscape.name!r} cannot be rebuilt on a worker; take it from "
                                 "the registry (landscapes.get) or give it a `rebuild` factory")
        landscape.parts()  # refuses, here and clearly, a landscape that cannot be split
        import jax

        # OpenES's candidates travel as offsets into its noise table
        size = optimizer.table_size(landscape.dimension) if hasattr(optimizer, "table_size") else None
        x64 = bool(jax.config.read("jax_enable_x64"))
        return _RayEvaluator(self, landscape, eval_key, optimizer, self._actors(landscape, size, x64))

    def _actors(self, landscape: Landscape, table_size: int | None, x64: bool) -> list:
        """The pool for this landscape (by how it is rebuilt) and noise table: kept across runs."""
        wanted = (_ray().cloudpickle.dumps(landscape.rebuild), table_size, x64)
        if self._pool is not None and self._pool[0] == wanted:
            return self._pool[1]
        self._kill_pool()
        self._wanted = (landscape.rebuild, self._table(table_size), x64)
        actors = [self._new_actor() for _ in range(self.workers)]
        ray = _ray()
        try:  # built, or the error now; never a wait for CPUs that are not there
            ray.get([actor.pid.remote() for actor in actors], timeout=ACTOR_START_TIMEOUT)
        except (ray.exceptions.GetTimeoutError, ray.exceptions.RayActorError) as error:
            free = ray.available_resources().get("CPU", 0)
            for actor in actors:
                with contextlib.suppress(ValueError, ray.exceptions.RayError):
                    ray.kill(actor)
            if isinstance(error, ray.exceptions.GetTimeoutError):
                raise RayUnavailable(f"{self.workers} workers of one CPU did not start within "
                                     f"{ACTOR_START_TIMEOUT:g} s: Ray has {free:g} free CPUs") from None
            raise RayUnavailable(f"a worker could not build landscape {landscape.name!r}: "
                                 f"{str(error).strip().splitlines()[-1]}") from None
        self._pool = (wanted, actors)
        return actors

    def _table(self, size: int | None):
        if size is None:
            return None
        if size not in self._tables:
            from sigmascope.optimizers import noise

            self._tables[size] = _ray().put(noise.noise_table(size))  # once; the actors share it
        return self._tables[size]

    def _new_actor(self):
        ray = _ray()
        remote = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(_Worker)
        rebuild, table, x64 = self._wanted
        return remote.remote(rebuild, table, x64, 1)

    def replace(self, actors: list, index: int) -> None:
        with contextlib.suppress(ValueError, _ray().exceptions.RayError):  # already gone
            _ray().kill(actors[index])
        actors[index] = self._new_actor()

    def release_workers(self) -> None:
        """End the evaluation actors kept for the last landscape, freeing their CPUs for other
        Ray work (a policy-gradient run's seed tasks); the next evaluation starts new ones."""
        self._kill_pool()

    def _kill_pool(self) -> None:
        if self._pool is not None:
            for actor in self._pool[1]:
                with contextlib.suppress(ValueError, _ray().exceptions.RayError):  # already gone
                    _ray().kill(actor)
            self._pool = None

    def close(self) -> None:
        ray = _ray()
        if ray.is_initialized():
            self._kill_pool()
            self._tables.clear()
            if self.started:
                ray.shutdown()
                if self.address is None:
                    _loopback_only(False)  # a later Ray in this process may join a cluster


class _RayEvaluator(Evaluator):
    def __init__(self, backend: RayBackend, landscape: Landscape, eval_key, optimizer, actors: list):
        super().__init__()
        self.backend, self.landscape, self.eval_key, self.optimizer = backend, landscape, eval_key, optimizer
        self.actors = actors
        self.parts = landscape.parts()
        # Bytes of the last generation: put once in the object store, sent with the tasks, and
        # returned by them (arguments, object references included, and results as pickled;
        # Ray's own framing not counted).
        self.traffic = {"put": 0, "tasks": 0, "returned": 0}

    def describe(self):
        return {"name": "ray", "workers": len(self.actors), "address": self.backend.address or "local",
                "events": self.events}

    def __call__(self, state, candidates, t):
        import jax

        ray = _ray()
        mean = np.asarray(state.mean)
        candidates = np.asarray(candidates)
        size = len(candidates) + 1
        key = jax.random.fold_in(self.eval_key, t)
        context = self.parts.begin(key, size)
        context_ref = ray.put(context)
        traffic = {"put": len(pickle.dumps(context)), "tasks": 0, "returned": 0}
        count = max(1, min(size, len(self.actors) * self.backend.parts_per_worker))
        bounds = np.linspace(0, size, count + 1).round().astype(int)
        pieces = [(int(a), int(b)) for a, b in itertools.pairwise(bounds) if b > a]
        draws = self.optimizer.noise_draws(state)
        if self.landscape.pure_jax:
            # The whole batch on one actor, by the local backend's own compiled program: XLA
            # splits a compiled loop across threads and vector lanes by the batch's shape, so a
            # part, or another program, can differ in the last bit; and a pure-JAX batch costs
            # microseconds, so cutting it would buy nothing.
            key_data = np.asarray(jax.random.key_data(self.eval_key))
            args = (mean, candidates if draws is None else None, np.asarray(getattr(state.params, "sigma", 0.0)),
                    *(draws if draws is not None else (None, None)), key_data, int(t))
            traffic["tasks"] += len(ray.cloudpickle.dumps(args))
            pieces = [(0, size)]

            def submit(actor, low, high):
                return actor.evaluate_compiled.remote(*args)
        elif draws is not None:
            starts = np.concatenate([[0], draws[0]]).astype(np.int64)
            signs = np.concatenate([[0], draws[1]]).astype(np.int8)  # sign 0: the mean itself
            mean_ref, sigma = ray.put(mean), np.asarray(state.params.sigma)
            traffic["put"] += mean.nbytes

            def submit(actor, low, high):
                args = (mean_ref, sigma, starts[low:high], signs[low:high], low, context_ref)
                traffic["tasks"] += len(ray.cloudpickle.dumps(args))
                return actor.evaluate_draws.remote(*args)
        else:
            batch = np.concatenate([mean[None], candidates])
            batch_ref = ray.put(batch)
            traffic["put"] += batch.nbytes

            def submit(actor, low, high):
                args = (batch_ref, low, high, context_ref)
                traffic["tasks"] += len(ray.cloudpickle.dumps(args))
                return actor.evaluate_thetas.remote(*args)

        results = self._dispatch(pieces, submit, t)
        traffic["returned"] = sum(len(pickle.dumps(result)) for result in results.values())
        self.traffic = traffic
        fitness = np.concatenate([results[piece][0] for piece in pieces])
        self.parts.finish(context, [results[piece][1] for piece in pieces])
        return fitness[0], fitness[1:]

    def _dispatch(self, pieces, submit, t):
        """Every piece evaluated once: handed to idle actors in order, a dead actor replaced and
        its piece handed out again. If the landscape raises, the pieces before the failing one
        are still evaluated, so that the error names the first failing member of the batch, as
        the local backend's does, whichever worker happened to fail first."""
        ray = _ray()
        waiting = list(pieces)
        running: dict[Any, tuple[int, tuple[int, int]]] = {}  # ref -> (actor index, piece)
        idle = list(range(len(self.actors)))
        results, failures, replaced = {}, {}, 0
        while waiting or running:
            while waiting and idle:
                index, piece = idle.pop(0), waiting.pop(0)
                running[submit(self.actors[index], *piece)] = (index, piece)
            done, _ = ray.wait(list(running), num_returns=1)
            index, piece = running.pop(done[0])
            try:
                results[piece] = ray.get(done[0])
                idle.append(index)
            except ray.exceptions.RayTaskError as error:
                failures[piece] = error.cause if isinstance(error.cause, Exception) else error
                waiting = [other for other in waiting if other < min(failures)]
                idle.append(index)
            except ray.exceptions.RayActorError as error:
                replaced += 1
                if replaced > MAX_REPLACEMENTS:
                    self._cancel(running)
                    raise EvaluationError(f"iteration {t}: {replaced} Ray workers died in one generation; giving up "
                                          f"(last: {type(error).__name__})") from None
                self.events.append({"iteration": int(t), "event": "worker died, replaced; its part evaluated again",
                                    "worker": index, "positions": [piece[0], piece[1] - 1],
                                    "error": type(error).__name__})
                self.backend.replace(self.actors, index)
                waiting.insert(0, piece)
                idle.append(index)
        if failures:
            piece = min(failures)
            cause = failures[piece]
            if isinstance(cause, EvaluationError):
                raise EvaluationError(f"landscape {self.landscape.name!r}, iteration {t}: {cause}") from None
            raise EvaluationError(f"landscape {self.landscape.name!r}, iteration {t}, positions "
                                  f"{piece[0]}-{piece[1] - 1} ({member(piece[0])} ...): {cause}") from None
        return results

    def _cancel(self, running) -> None:
        ray = _ray()
        for ref in running:
            ray.cancel(ref, force=False)
