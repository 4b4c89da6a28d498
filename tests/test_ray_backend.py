"""The Ray backend against the local one: the same records bit for bit, listeners on loopback only,
a dead worker replaced, a failing candidate named. One local Ray of 2 CPUs serves the module."""

import dataclasses
import functools
import os
import subprocess
import sys

import numpy as np
import psutil
import pytest
from needed_tools import require
from record_checks import assert_same_record

from sigmascope import landscapes, optimizers
from sigmascope.landscapes.base import Landscape
from sigmascope.landscapes.mujoco import humanoid
from sigmascope.optimizers.backends import EvaluationError
from sigmascope.optimizers.run_setup import run_keys

try:
    import ray
    from ray import cloudpickle
except ImportError:  # pragma: no cover - CI installs it
    ray = None

DIMENSION = 10


@pytest.fixture(scope="module")
def backend():
    require(ray is not None, "Ray", "pip install -e '.[dev]'")
    from sigmascope.optimizers.ray_backend import RayBackend

    # Landscapes defined in this file travel to the workers by value, not by module name.
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    with RayBackend(workers=2) as started:
        yield started
    assert not ray.is_initialized()


def small_humanoid() -> Landscape:
    """Humanoid-v5 with 40-step episodes: stochastic resets and observation statistics."""
    landscape = humanoid.make(episode_steps=40)
    return dataclasses.replace(landscape, rebuild=small_humanoid)


def test_a_local_ray_listens_on_loopback_only(backend):
    ray.get([actor.pid.remote() for actor in backend._actors(landscapes.get("donut"), None, True)])
    addresses = set()
    me = psutil.Process()
    for process in [me, *me.children(recursive=True)]:
        try:
            addresses |= {(process.name(), c.laddr.ip) for c in process.net_connections(kind="inet")
                          if c.status == psutil.CONN_LISTEN}
        except psutil.Error:
            continue
    names = {name for name, _ in addresses}
    assert {"gcs_server", "raylet"} <= names  # Ray's own servers were seen ...
    outside = {(name, ip) for name, ip in addresses if ip not in ("127.0.0.1", "::ffff:127.0.0.1", "::1")}
    assert not outside  # ... and every listener is on loopback


def test_openai_es_on_the_humanoid_gives_the_local_record(backend):
    es = optimizers.OpenES(sigma=0.02, population_size=10, learning_rate=0.01, update="adam")
    local = optimizers.run(es, small_humanoid(), 4, seed=3, population_every=2)
    distributed = optimizers.run(es, small_humanoid(), 4, seed=3, population_every=2, backend=backend)
    assert_same_record(local, distributed)
    assert distributed.landscape_state["normalizer"]["count"] > 1  # the statistics learnt, from the workers' sums
    assert distributed.run["backend"] == {"name": "ray", "workers": 2, "address": "local", "events": []}
    assert local.run["backend"] == {"name": "local"}


@pytest.mark.parametrize("spec, args", [("gym:CartPole-v1", {"normalize_observations": True}),
                                        ("jax:Pendulum-v1", {"hidden": [4]})])
def test_a_users_referenced_landscape_on_ray_gives_the_local_record(backend, spec, args):
    """Workers make the landscape again from its reference (a gymnasium environment with learnt
    observation statistics; the JAX classic control), not from a built-in name."""
    es = optimizers.OpenES(sigma=0.1, population_size=10, learning_rate=0.05)
    local = optimizers.run(es, landscapes.get(spec, args), 3, seed=1)
    distributed = optimizers.run(es, landscapes.get(spec, args), 3, seed=1, backend=backend)
    assert_same_record(local, distributed)
    assert distributed.landscape["reference"] == {"spec": spec, "args": args}


def test_bytes_per_candidate_do_not_grow_with_the_policy(backend):
    """OpenES's candidates travel as offsets: beyond the one put of the mean, a task's bytes are
    the same for 10 and 10,000 parameters; other optimizers' candidates are put whole."""
    import jax

    sizes = {}
    for dimension in (10, 10_000):
        landscape = sphere(dimension)
        es = optimizers.OpenES(sigma=0.1, population_size=20)
        evaluator = backend.evaluator(landscape, jax.random.key(0), es)
        state = es.init(np.zeros(dimension), 0)
        candidates, state = es.ask(state)
        evaluator(state, candidates, 0)
        sizes[dimension] = dict(evaluator.traffic)
        assert sizes[dimension]["put"] - 8 * dimension < 1000  # the mean, and the small context
    # The same but for a few bytes of varint-coded ids in the object references:
    assert abs(sizes[10]["tasks"] - sizes[10_000]["tasks"]) < 100
    assert abs(sizes[10]["returned"] - sizes[10_000]["returned"]) < 100
    ga = optimizers.GeneticAlgorithm(sigma=0.1, population_size=20, truncation=4)
    evaluator = backend.evaluator(sphere(10_000), jax.random.key(0), ga)
    state = ga.init(np.zeros(10_000), 0)
    candidates, state = ga.ask(state)
    evaluator(state, candidates, 0)
    assert evaluator.traffic["put"] >= 21 * 10_000 * 8  # the whole batch, once


@pytest.mark.parametrize("name", ["guided-es", "cma-es"])
def test_candidates_sent_whole_give_the_local_record_too(backend, name):
    """Guided-ES (surrogate subspace draws) and CMA-ES (pycma's) on the MuJoCo pendulum."""
    if name == "guided-es":
        optimizer = optimizers.GuidedES(sigma=0.01, alpha=0.5, subspace=1, population_size=4, learning_rate=0.01)
    else:
        optimizer = optimizers.CMAES(sigma=0.1, population_size=4)
    local = optimizers.run(optimizer, landscapes.get("pendulum-swingup"), 3, seed=1)
    distributed = optimizers.run(optimizer, landscapes.get("pendulum-swingup"), 3, seed=1, backend=backend)
    assert_same_record(local, distributed)


@pytest.mark.parametrize("name", ["fleeting-peaks", "donut"])
def test_pure_jax_landscapes_give_the_local_record_too(backend, name):
    """Evaluated on one actor by the local backend's own compiled program (a part of another
    shape could round differently): OpenES's offsets on the fleeting peaks, CMA-ES on the donut."""
    if name == "donut":
        optimizer = optimizers.CMAES(sigma=0.3)
    else:
        optimizer = optimizers.OpenES(sigma=0.1, population_size=20)
    local = optimizers.run(optimizer, landscapes.get(name), 20, seed=0, population_every=5)
    distributed = optimizers.run(optimizer, landscapes.get(name), 20, seed=0, population_every=5, backend=backend)
    assert_same_record(local, distributed)


def test_a_worker_that_dies_is_replaced_and_its_part_evaluated_again(backend, tmp_path):
    marker = tmp_path / "died-once"
    landscape = dataclasses.replace(sphere(DIMENSION), rebuild=functools.partial(dying_sphere, str(marker)))
    es = optimizers.OpenES(sigma=0.1, population_size=8)
    distributed = optimizers.run(es, landscape, 3, seed=0, backend=backend)
    local = optimizers.run(es, sphere(DIMENSION), 3, seed=0)
    assert_same_record(local, distributed)
    assert marker.exists()
    events = distributed.run["backend"]["events"]
    assert len(events) == 1
    assert events[0]["iteration"] == 0 and "replaced" in events[0]["event"]
    assert events[0]["error"] in ("ActorDiedError", "ActorUnavailableError", "RayActorError")


@pytest.mark.parametrize("where", ["local", "ray"])
def test_a_candidate_that_raises_is_named(backend, where):
    landscape = dataclasses.replace(sphere(DIMENSION, refuse_above=1.2),
                                    rebuild=functools.partial(sphere, DIMENSION, 1.2))
    es = optimizers.OpenES(sigma=1.0, population_size=20)
    state = es.init(np.zeros(DIMENSION), run_keys(0)[0])  # the runner's key of seed 0
    candidates, _ = es.ask(state)
    culprit = int(np.flatnonzero(np.asarray(candidates)[:, 0] > 1.2)[0])
    with pytest.raises(EvaluationError, match=rf"iteration 0: candidate {culprit} \(batch position {culprit + 1}\) "
                                              r"raised ValueError: theta\[0\] = [0-9.]+ is out of range"):
        optimizers.run(es, landscape, 2, seed=0, backend=backend if where == "ray" else None)


@pytest.mark.parametrize("recipe", ["kurenkov2021", "lehman2018_humanoid"])
def test_the_mujoco_recipes_run_on_ray_to_the_local_records(backend, recipe, monkeypatch):
    """The pendulum recipe (Guided-ES, vanilla ES, CMA-ES) and the humanoid one (ES, GA), cut short."""
    import importlib

    module = importlib.import_module(f"sigmascope.recipes.{recipe}")
    if recipe == "lehman2018_humanoid":  # the GA's re-evaluations, fewer: 2 x 3 episodes, not 10 x 30
        monkeypatch.setattr(module, "ELITE_CANDIDATES", 2)
        monkeypatch.setattr(module, "ELITE_EPISODES", 3)
    budget = 40 if recipe == "kurenkov2021" else 2  # real episodes per run / iterations
    local = module.run_all(seeds=[0], iterations=budget)
    distributed = module.run_all(seeds=[0], iterations=budget, backend=backend)
    assert [m.slug for m, _ in local] == [m.slug for m, _ in distributed]
    for (_, a), (_, b) in zip(local, distributed):
        assert_same_record(a, b)


def test_the_cli_refuses_ray_for_a_compiled_recipe(tmp_path):
    result = subprocess.run([sys.executable, "-m", "sigmascope", "reproduce", "lehman2018", "--out", str(tmp_path),
                             "--backend", "ray"], capture_output=True, text=True, check=False, timeout=120)
    assert result.returncode == 2
    assert "runs as compiled JAX calls" in result.stderr and "Traceback" not in result.stderr


def test_run_on_ray_from_the_command_line(tmp_path):
    require(ray is not None, "Ray", "pip install -e '.[dev]'")
    common = ["--landscape", "pendulum-swingup", "--optimizer", "es", "--sigma", "0.05", "--population", "4",
              "--iterations", "3"]
    for folder, extra in (("local", []), ("ray", ["--backend", "ray", "--workers", "2"])):
        result = subprocess.run([sys.executable, "-m", "sigmascope", "run", *common, "--out", str(tmp_path / folder),
                                 *extra], capture_output=True, text=True, check=False, timeout=300, env={**os.environ})
        assert result.returncode == 0, result.stderr
    (local,), (distributed,) = (optimizers.find_records([tmp_path / f]) for f in ("local", "ray"))
    assert_same_record(optimizers.RunRecord.load(local), optimizers.RunRecord.load(distributed))


def test_policy_gradient_seeds_on_ray_give_the_local_records(backend, tmp_path):
    """`run --optimizer trpo --backend ray`: one Ray task per seed (after the ES tests' actors
    gave their CPUs back), each record the local run's bit for bit (the humanoid's episodes do
    not depend on the workers' single thread)."""
    from sigmascope import cli
    from sigmascope.optimizers.policy_gradient.on_ray import train_seeds
    from sigmascope.optimizers.policy_gradient.train import train

    landscape = landscapes.get("humanoid-200")
    distributed = list(train_seeds(backend, "trpo", landscape, 1, [3, 1], environments=4))
    assert [record.seed for record in distributed] == [3, 1]
    for record in distributed:
        local = train("trpo", landscapes.get("humanoid-200"), 1, seed=record.seed, environments=4)
        assert_same_record(local, record)
        assert record.run["env_steps"] == local.run["env_steps"] == [1024]
    out = tmp_path / "pg"
    assert cli.main(["run", "--optimizer", "trpo", "--landscape", "humanoid-200", "--iterations", "1",
                     "--seeds", "0,1", "--backend", "ray", "--out", str(out)]) == 0
    saved = [optimizers.RunRecord.load(path) for path in sorted(out.glob("*.run.npz"))]
    assert [record.seed for record in saved] == [0, 1] and all(r.optimizer["name"] == "trpo" for r in saved)


# -- landscapes for the tests --------------------------------------------------------------------


def sphere(dimension: int, refuse_above: float | None = None) -> Landscape:
    """-|theta - 1|^2 in numpy; raises for a first coordinate above ``refuse_above``."""

    def fitness(thetas, key=None):
        thetas = np.asarray(thetas, dtype=float)
        if refuse_above is not None:
            for row in thetas.reshape(-1, dimension):
                if row[0] > refuse_above:
                    raise ValueError(f"theta[0] = {row[0]:.3f} is out of range")
        return -np.sum((thetas - 1.0) ** 2, axis=-1)

    return Landscape(name="sphere", description="test sphere", dimension=dimension, start=(0.0,) * dimension,
                     fitness_fn=fitness, pure_jax=False, rebuild=functools.partial(sphere, dimension, refuse_above))


def dying_sphere(marker: str) -> Landscape:
    """The sphere, in a worker whose process exits at its first evaluation, once per test."""
    base = sphere(DIMENSION)

    def fitness(thetas, key=None):
        try:
            os.close(os.open(marker, os.O_CREAT | os.O_EXCL))  # one worker only wins the race
        except FileExistsError:
            return base.fitness_fn(thetas, key)
        os._exit(1)

    return dataclasses.replace(base, fitness_fn=fitness)
