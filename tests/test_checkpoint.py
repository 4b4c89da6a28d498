"""Checkpoint and resume: an interrupted run, resumed, ends with the record of an uninterrupted run
of the same seed (wall times aside), through the API (Ctrl-C) and the command line (SIGKILL)."""

import json
import signal

import numpy as np
import pytest
from killed_runs import killed_after, sigmascope
from record_checks import assert_same_record

from sigmascope import landscapes, optimizers
from sigmascope.landscapes.mujoco import humanoid
from sigmascope.optimizers.checkpoint import CheckpointError


def interrupt_at(iteration: int):
    def progress(done, total):
        if done == iteration:
            raise KeyboardInterrupt

    return progress


CASES = {
    # name: (optimizer, landscape factory, iterations, options)
    "openai-es, pendulum": (lambda: optimizers.OpenES(sigma=0.05, population_size=4, learning_rate=0.02, update="adam"),
                            lambda: landscapes.get("pendulum-swingup"), 7, {"population_every": 2}),
    "guided-es, least squares": (lambda: optimizers.GuidedES(sigma=0.1, alpha=0.5, subspace=2, population_size=6,
                                                             learning_rate=0.05),
                                 lambda: landscapes.get("least-squares"), 9, {"mean_every": 2}),
    "cma-es (replayed), donut": (lambda: optimizers.CMAES(sigma=0.3), lambda: landscapes.get("donut"), 9, {}),
    "openai-es, humanoid's statistics": (lambda: optimizers.OpenES(sigma=0.02, population_size=6),
                                         lambda: humanoid.make(episode_steps=30), 5, {}),
    "ga, stopping early": (lambda: optimizers.GeneticAlgorithm(sigma=0.2, population_size=8, truncation=2),
                           lambda: landscapes.get("donut"), 40, {"stop_at": 0.5, "stop_patience": 2}),
}


@pytest.mark.parametrize("case", CASES)
def test_a_run_interrupted_and_resumed_gives_the_uninterrupted_record(tmp_path, case):
    make_optimizer, make_landscape, iterations, options = CASES[case]
    whole = optimizers.run(make_optimizer(), make_landscape(), iterations, seed=2, **options)
    checkpoint = tmp_path / "run.ckpt.npz"
    stop = min(4, whole.iterations - 1)
    with pytest.raises(KeyboardInterrupt):
        optimizers.run(make_optimizer(), make_landscape(), iterations, seed=2, checkpoint=checkpoint,
                       checkpoint_every=3, progress=interrupt_at(stop), **options)
    assert checkpoint.exists()
    resumed = optimizers.run(make_optimizer(), make_landscape(), iterations, seed=2, checkpoint=checkpoint, **options)
    assert resumed.run["resumed_at"] == stop
    assert_same_record(whole, resumed)
    assert np.all(np.diff(resumed.arrays["wall_time"]) >= 0)  # the clock goes on from the time already spent


def test_a_checkpoint_of_another_run_is_refused(tmp_path):
    checkpoint = tmp_path / "run.ckpt.npz"
    es = optimizers.OpenES(sigma=0.05, population_size=4)
    with pytest.raises(KeyboardInterrupt):
        optimizers.run(es, landscapes.get("pendulum-swingup"), 6, seed=0, checkpoint=checkpoint,
                       progress=interrupt_at(2))
    with pytest.raises(CheckpointError, match="belongs to another run"):
        optimizers.run(es, landscapes.get("pendulum-swingup"), 6, seed=1, checkpoint=checkpoint)
    checkpoint.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        optimizers.run(es, landscapes.get("pendulum-swingup"), 6, seed=0, checkpoint=checkpoint)


def test_sigkill_mid_run_then_resume_gives_the_uninterrupted_record(tmp_path):
    """The command line: killed with SIGKILL (no chance to clean up) after a few checkpoints,
    `sigmascope run --resume DIR` finishes both seeds; the records equal a run never killed."""
    flags = ["--landscape", "pendulum-swingup", "--optimizer", "es", "--sigma", "0.05", "--population", "4",
             "--learning-rate", "0.02", "--iterations", "60", "--seeds", "0-1", "--checkpoint-every", "5"]
    killed, whole = tmp_path / "killed", tmp_path / "whole"
    reached, returncode = killed_after(flags, killed, 15)
    assert reached, "no checkpoint in time"
    assert returncode == -signal.SIGKILL
    assert not optimizers.find_records([killed])  # nothing finished: the kill came mid-way through seed 0

    resumed = sigmascope("run", "--resume", str(killed), timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    uninterrupted = sigmascope("run", *flags, "--out", str(whole), timeout=300)
    assert uninterrupted.returncode == 0, uninterrupted.stderr
    pairs = {}
    for folder in (killed, whole):
        for path in optimizers.find_records([folder]):
            record = optimizers.RunRecord.load(path)
            pairs.setdefault(record.seed, []).append(record)
    assert sorted(pairs) == [0, 1]
    for first, second in pairs.values():
        assert_same_record(first, second)
    assert pairs[0][0].run["resumed_at"] >= 15
    assert not (killed / "checkpoints").exists()  # gone with the last of them

    again = sigmascope("run", "--resume", str(killed), timeout=120)
    assert again.returncode == 0 and "every run is finished already" in again.stdout


def test_resume_refuses_what_it_cannot_use(tmp_path):
    missing = sigmascope("run", "--resume", str(tmp_path), timeout=60)
    assert missing.returncode == 2 and "holds no run.json" in missing.stderr
    (tmp_path / "run.json").write_text(json.dumps({"landscape": "donut"}))
    other = sigmascope("run", "--resume", str(tmp_path), timeout=60)
    assert other.returncode == 2 and "not a run file" in other.stderr
    both = sigmascope("run", "--resume", str(tmp_path), "--landscape", "donut", timeout=60)
    assert both.returncode == 2 and "drop --landscape" in both.stderr
    for result in (missing, other, both):
        assert "Traceback" not in result.stderr


# -- crafted checkpoints (a shared --out folder): each is refused in one CheckpointError ------

CRAFTED_RUN = (lambda: optimizers.OpenES(sigma=0.05, population_size=4), lambda: landscapes.get("donut"), 8,
               {"population_every": 2, "mean_every": 2})
REPLAYED_RUN = (lambda: optimizers.CMAES(sigma=0.3), lambda: landscapes.get("donut"), 9, {})


@pytest.fixture(scope="module")
def genuine(tmp_path_factory):
    """Checkpoints of real runs interrupted after 5 iterations: an OpenES one (state as leaves,
    keeping every 2nd mean and population) and a CMA-ES one (resumed by replay)."""
    folder = tmp_path_factory.mktemp("genuine")
    paths = {}
    for name, (make_optimizer, make_landscape, iterations, options) in {"es": CRAFTED_RUN,
                                                                        "cma": REPLAYED_RUN}.items():
        paths[name] = folder / f"{name}.ckpt.npz"
        with pytest.raises(KeyboardInterrupt):
            optimizers.run(make_optimizer(), make_landscape(), iterations, seed=2, checkpoint=paths[name],
                           progress=interrupt_at(5), **options)
    return paths


def _craft(source, target, change) -> None:
    """``target``: the checkpoint at ``source`` with ``change(arrays, meta)`` applied."""
    with np.load(source) as data:
        arrays = dict(data)
    meta = json.loads(str(arrays.pop("meta")))
    change(arrays, meta)
    np.savez(target, meta=np.asarray(json.dumps(meta)), **arrays)


def _set(name, value):
    return lambda arrays, meta: arrays.__setitem__(name, value(arrays[name]) if callable(value) else value)


def _key_leaves(value):
    return lambda arrays, meta: meta.__setitem__("key_leaves", value(meta["key_leaves"]))


def _told_instead_of_leaves(arrays, meta):
    for name in [name for name in arrays if name.startswith("leaf.")]:
        del arrays[name]
    arrays["told"], meta["key_leaves"] = np.zeros((5, 4)), []


CRAFTED = {
    # name: (change to the OpenES checkpoint, what the refusal says)
    "key_shape": (_set("leaf.1", np.zeros(3, dtype=np.uint32)), r"leaf\.1 holds uint32\[3\], the state's key data"),
    "key_dtype": (_set("leaf.1", np.zeros(2, dtype=np.int64)), r"leaf\.1 holds int64\[2\], the state's key data"),
    "key_leaves_all_true": (_key_leaves(lambda flags: [True] * len(flags)), "do not say which"),
    "key_leaves_ints": (_key_leaves(lambda flags: [int(flag) for flag in flags]), "not a list of booleans"),
    "key_leaves_short": (_key_leaves(lambda flags: flags[:-1]), "do not say which"),
    "leaf_unicode": (_set("leaf.0", np.asarray(["a", "b"])), r"leaf\.0 holds strings"),
    "leaf_shape": (_set("leaf.0", np.zeros(3, dtype=np.float32)), r"leaf\.0 holds float32\[3\], the state's leaf"),
    "leaf_kind": (_set("leaf.4", np.asarray(1.5, dtype=np.float32)), r"leaf\.4 holds float32\[\]"),
    "leaf_missing": (lambda arrays, meta: arrays.pop("leaf.12"), r"lacks leaf\.12"),
    "told_in_a_leaves_run": (_told_instead_of_leaves, "replays an engine"),
    "hist_dim": (_set("history.mean", np.zeros((3, 3))), r"history\.mean has shape \(3, 3\), not the \(3, 2\)"),
    "hist_mean_rows": (_set("history.mean", np.zeros((5, 2))), r"history\.mean has shape \(5, 2\)"),
    "hist_2d": (_set("history.fitness", np.zeros((5, 2))), r"history\.fitness has shape \(5, 2\), not the \(5,\)"),
    "hist_short": (_set("history.sigma", lambda sigma: sigma[:3]), r"history\.sigma has shape \(3,\)"),
    "hist_missing": (lambda arrays, meta: arrays.pop("history.wall_time"), r"lacks history\.wall_time"),
    "hist_strings": (_set("history.sigma", np.asarray(["x"] * 5)), r"history\.sigma holds strings"),
    "hist_bool": (_set("history.fitness", np.ones(5, dtype=bool)), r"history\.fitness holds bool, not numbers"),
    "hist_float_counts": (_set("history.evaluations", np.arange(5.0)), "not integers"),
    "population_dim": (_set("history.population", np.zeros((3, 4, 3))), r"history\.population has shape"),
    "population_2d": (_set("history.population", np.zeros((3, 8))), r"history\.population has shape"),
    "population_fitness_size": (_set("history.population_fitness", np.zeros((3, 5))),
                                r"history\.population_fitness has shape \(3, 5\), not the \(3, 4\)"),
    "population_iterations_float": (_set("history.population_iterations", np.asarray([0.0, 2.0, 4.0])),
                                    "not integers"),
    "population_iterations_values": (_set("history.population_iterations", np.asarray([0, 1, 2])),
                                     "not the iterations whose populations are kept"),
}


@pytest.mark.parametrize("case", CRAFTED)
def test_a_crafted_checkpoint_is_refused_before_the_run_goes_on(tmp_path, genuine, case):
    change, message = CRAFTED[case]
    checkpoint = tmp_path / "run.ckpt.npz"
    _craft(genuine["es"], checkpoint, change)
    make_optimizer, make_landscape, iterations, options = CRAFTED_RUN
    with pytest.raises(CheckpointError, match=message) as refused:
        optimizers.run(make_optimizer(), make_landscape(), iterations, seed=2, checkpoint=checkpoint, **options)
    assert str(checkpoint) in str(refused.value) and "\n" not in str(refused.value)


REPLAY_CRAFTED = {
    "told_width": (_set("told", np.zeros((5, 7))), r"told has shape \(5, 7\), not the \(5, 6\)"),
    "told_rows": (_set("told", lambda told: told[:4]), r"told has shape \(4, 6\)"),
    "told_1d": (_set("told", lambda told: told[:, 0]), r"told has shape \(5,\)"),
    "told_strings": (_set("told", np.full((5, 6), "1")), "told holds strings"),
    "told_missing": (lambda arrays, meta: arrays.pop("told"), "lacks told"),
}


@pytest.mark.parametrize("case", REPLAY_CRAFTED)
def test_a_crafted_replay_checkpoint_is_refused(tmp_path, genuine, case):
    change, message = REPLAY_CRAFTED[case]
    checkpoint = tmp_path / "run.ckpt.npz"
    _craft(genuine["cma"], checkpoint, change)
    make_optimizer, make_landscape, iterations, options = REPLAYED_RUN
    with pytest.raises(CheckpointError, match=message):
        optimizers.run(make_optimizer(), make_landscape(), iterations, seed=2, checkpoint=checkpoint, **options)


def test_resume_answers_a_crafted_checkpoint_in_one_line(tmp_path):
    """`sigmascope run --resume DIR` on a shared folder whose checkpoint was tampered with: exit 2
    and one line naming the file, no traceback."""
    flags = ["--landscape", "pendulum-swingup", "--optimizer", "es", "--sigma", "0.05", "--population", "4",
             "--iterations", "5000", "--seeds", "0", "--checkpoint-every", "2"]
    killed_after(flags, tmp_path, 2)
    [checkpoint] = (tmp_path / "checkpoints").glob("*-seed0.ckpt.npz")
    _craft(checkpoint, checkpoint, CRAFTED["key_shape"][0])
    resumed = sigmascope("run", "--resume", str(tmp_path), timeout=120)
    assert resumed.returncode == 2, resumed.stderr
    [line] = resumed.stderr.strip().splitlines()
    assert checkpoint.name in line and "leaf.1 holds uint32[3]" in line


