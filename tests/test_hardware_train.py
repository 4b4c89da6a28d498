"""``sigmascope hardware train`` against the emulated rig, in lock-step faster than real time (the
Python emulator and the reference firmware): Guided-ES with the JAX twin's surrogate (Algorithm
2) improves the cost in a few episodes, and a run killed mid-iteration resumes from its
checkpoint without running an episode twice."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from needed_tools import require
from record_checks import assert_same_record

from sigmascope.optimizers import OptimizerError, RunRecord

TRAIN = [sys.executable, "-m", "sigmascope", "hardware", "train", "--emulate", "--iterations", "3",
         "--episode-steps", "100"]


def _episodes(folder):
    path = folder / "episodes.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


@pytest.mark.slow
@pytest.mark.parametrize("emulator", [[], ["--firmware"]], ids=["python", "firmware"])
def test_a_short_training_on_the_emulated_rig_improves_the_cost(tmp_path, emulator):
    if emulator:
        require(shutil.which("gcc") is not None, "gcc", "apt-get install gcc libc6-dev")
    result = subprocess.run([*TRAIN, "--speed", "max", *emulator, "--out", str(tmp_path)], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    episodes = _episodes(tmp_path)
    assert len(episodes) == 10  # 3 iterations x (the mean and 2 candidates), then the final mean
    means = [row["cost"] for row in episodes if row["episode"] == 0]
    assert means[0] == pytest.approx(100 * 0.125**2 * 9.8**2 * 0.155**2, rel=0.01)  # hanging at rest, 100 steps
    assert means[-1] < means[0] - 0.02, means  # the swing has begun
    assert "cost of the mean by iteration" in result.stdout
    record = RunRecord.load(tmp_path / "run.run.npz")  # an ordinary run record, like any other
    assert record.iterations == 3 and record.final_fitness == -means[-1]
    assert not (tmp_path / "checkpoint.npz").exists()
    journal = tmp_path / "journal"
    assert (journal / "bytes.log").stat().st_size > 0 and (journal / "samples.jsonl").stat().st_size > 0


@pytest.mark.slow
def test_a_killed_training_resumes_where_it_stopped(tmp_path):
    # 5 x real time: fast, and slow enough that the kill lands within the run.
    process = subprocess.Popen([*TRAIN, "--speed", "5", "--out", str(tmp_path)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 200
        while len(_episodes(tmp_path)) < 4 and time.monotonic() < deadline:  # into iteration 1
            assert process.poll() is None, process.stderr.read()[-2000:]
            time.sleep(0.1)
        os.kill(process.pid, signal.SIGKILL)  # no chance to clean up
        process.wait(timeout=20)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    before = _episodes(tmp_path)
    assert len(before) >= 4 and (tmp_path / "checkpoint.npz").exists()
    resumed = subprocess.run([*TRAIN, "--speed", "5", "--out", str(tmp_path)], capture_output=True, text=True,
                             timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "resuming at iteration 1, episode" in resumed.stdout
    after = _episodes(tmp_path)
    pairs = [(row["iteration"], row["episode"]) for row in after]
    assert pairs == [(i, j) for i in range(3) for j in range(3)] + [(3, 0)]  # every episode once, in order
    assert after[:len(before)] == before  # nothing before the kill was redone or lost


def test_cma_es_trains_on_the_emulated_rig(tmp_path, capsys):
    """``hardware train --optimizer cma-es`` (pycma, resumed by replay; the replay itself is
    tests/test_checkpoint.py's): one iteration on the emulated rig in lock-step runs the mean and
    6 candidates, then the final mean, each one episode, into an ordinary run record."""
    from sigmascope import cli

    assert cli.main(["hardware", "train", "--emulate", "--speed", "max", "--optimizer", "cma-es", "--iterations", "1",
                     "--episode-steps", "50", "--out", str(tmp_path)]) == 0
    assert [(row["iteration"], row["episode"]) for row in _episodes(tmp_path)] == [(0, j) for j in range(7)] + [(1, 0)]
    record = RunRecord.load(tmp_path / "run.run.npz")
    assert record.optimizer["name"] == "cma-es" and record.iterations == 1
    assert "cost of the mean by iteration" in capsys.readouterr().out


def test_resuming_asks_for_the_same_candidates_and_repairs_the_log(tmp_path):
    """On a toy landscape (deterministic, instant): a run interrupted in iteration 1, whose last log
    line was lost as if killed between the checkpoint and the log, resumes to exactly the episodes
    and costs of a run that was never interrupted."""
    import numpy as np

    from sigmascope.hardware.train import train
    from sigmascope.landscapes import Landscape
    from sigmascope.optimizers import OpenES

    calls = {"count": 0, "stop_at": None}

    def fitness(thetas, key=None):
        calls["count"] += 1
        if calls["count"] == calls["stop_at"]:
            raise KeyboardInterrupt
        return -np.sum((np.asarray(thetas) - 0.5) ** 2, axis=-1)

    toy = Landscape(name="toy", description="a bowl", dimension=3, start=(0.0, 0.0, 0.0), fitness_fn=fitness,
                    deterministic=False, pure_jax=False)
    es = OpenES(sigma=0.1, population_size=4, learning_rate=0.1)
    whole = train(toy, es, 3, tmp_path / "whole", seed=4)
    assert calls["count"] == 3 * 5 + 1  # the mean and 4 candidates per iteration, then the final mean alone
    calls.update(count=0, stop_at=8)  # iteration 1's third episode
    with pytest.raises(KeyboardInterrupt):
        train(toy, es, 3, tmp_path / "cut", seed=4)
    log = tmp_path / "cut" / "episodes.jsonl"
    log.write_text("\n".join(log.read_text().splitlines()[:-1]) + "\n")  # the last line never made it
    calls.update(count=0, stop_at=None)
    resumed = train(toy, es, 3, tmp_path / "cut", seed=4)
    assert_same_record(resumed, whole)
    assert resumed.final_fitness > resumed.fitness[0] and np.isnan(resumed.final_expected_fitness)
    assert _episodes(tmp_path / "cut") == _episodes(tmp_path / "whole")
    calls.update(count=0)
    assert_same_record(train(toy, es, 3, tmp_path / "cut", seed=4), whole)
    assert calls["count"] == 0  # a finished run runs no episode
    with pytest.raises(OptimizerError, match="finished run of another kind"):
        train(toy, es, 5, tmp_path / "cut", seed=4)


class _SpunRig:
    """A rig whose arm rests ``turns`` whole turns (plus a little) from its zero, as it does
    after an episode that swung it round: each step hands the controller a STATE."""

    class _State(dict):
        kind = "STATE"

    def __init__(self, turns: int, counts_per_rev: int = 4096):
        from types import SimpleNamespace

        self.info, self.turns = SimpleNamespace(counts_per_rev=counts_per_rev), turns

    def episode(self, controller, steps, rate_hz):
        cpr, commands = self.info.counts_per_rev, []
        for t in range(steps):  # a made-up swing: the policy's commands are what is compared
            position = self.turns * cpr + int(300 * np.sin(0.2 * t)) + 7
            commands.append(controller(self._State(position=position, velocity=int(60 * np.cos(0.2 * t)))))
        return commands


def test_each_rig_episode_counts_its_angle_from_the_whole_turn_it_starts_in():
    """After a spin the arm hangs whole turns from the encoder's zero; the policy was trained
    (and the twin simulates) from phi = 0, so what it sees, and commands, must not change."""
    from sigmascope.hardware.rig import RigTask
    from sigmascope.landscapes.mujoco import Policy, pendulum

    policy = Policy.mlp(2 * pendulum.HISTORY, (16,), 1, squash=True)
    theta = policy.initial(seed=1) * 3
    at_zero = RigTask(_SpunRig(0), policy)._episode(theta)
    for turns in (3, -2):
        assert RigTask(_SpunRig(turns), policy)._episode(theta) == at_zero
    assert len(set(at_zero)) > 10  # the commands follow the swing


def test_a_damaged_or_foreign_episode_file_is_ignored_not_trusted(tmp_path):
    """The rig folder's in-progress file may be damaged or from someone else: anything that is
    not a map of iterations to their batch digest and costs is ignored (the episodes run again)."""
    from sigmascope.hardware.train import _read_json, _rows

    path = tmp_path / "evaluated.json"
    path.write_text(json.dumps({"0": [1, 2], "1": {"batch_sha256": "ab", "done": ["x"]},
                                "2": {"batch_sha256": "cd", "done": [1.5, 2]}}))
    assert _read_json(path) == {"2": {"batch_sha256": "cd", "done": [1.5, 2]}}
    path.write_text("[" * 100_000)
    assert _read_json(path) == {}
    log = tmp_path / "log.jsonl"
    log.write_text('{"iteration": 0}\n[1]\n{"iteration": 1, "cost"')
    assert _rows(log) == [{"iteration": 0}]
