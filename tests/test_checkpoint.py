"""Checkpoint and resume: an interrupted run, resumed, ends with the record of an uninterrupted run
of the same seed (wall times aside), through the API (Ctrl-C) and the command line (SIGKILL)."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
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


def _sigmascope(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "sigmascope", *args], capture_output=True, text=True, check=False,
                          stdin=subprocess.DEVNULL, **kwargs)


def test_sigkill_mid_run_then_resume_gives_the_uninterrupted_record(tmp_path):
    """The command line: killed with SIGKILL (no chance to clean up) after a few checkpoints,
    `sigmascope run --resume DIR` finishes both seeds; the records equal a run never killed."""
    flags = ["--landscape", "pendulum-swingup", "--optimizer", "es", "--sigma", "0.05", "--population", "4",
             "--learning-rate", "0.02", "--iterations", "60", "--seeds", "0-1", "--checkpoint-every", "5"]
    killed, whole = tmp_path / "killed", tmp_path / "whole"
    process = subprocess.Popen([sys.executable, "-m", "sigmascope", "run", *flags, "--out", str(killed)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not _checkpoint_at_least(killed / "checkpoints", 15):
            assert process.poll() is None, "the run ended before it could be killed"
            time.sleep(0.05)
        assert _checkpoint_at_least(killed / "checkpoints", 15), "no checkpoint in time"
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=30)
    assert process.returncode == -signal.SIGKILL
    assert not optimizers.find_records([killed])  # nothing finished: the kill came mid-way through seed 0

    resumed = _sigmascope("run", "--resume", str(killed), timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    uninterrupted = _sigmascope("run", *flags, "--out", str(whole), timeout=300)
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

    again = _sigmascope("run", "--resume", str(killed), timeout=120)
    assert again.returncode == 0 and "every run is finished already" in again.stdout


def test_resume_refuses_what_it_cannot_use(tmp_path):
    missing = _sigmascope("run", "--resume", str(tmp_path), timeout=60)
    assert missing.returncode == 2 and "holds no run.json" in missing.stderr
    (tmp_path / "run.json").write_text(json.dumps({"landscape": "donut"}))
    other = _sigmascope("run", "--resume", str(tmp_path), timeout=60)
    assert other.returncode == 2 and "not a run file" in other.stderr
    both = _sigmascope("run", "--resume", str(tmp_path), "--landscape", "donut", timeout=60)
    assert both.returncode == 2 and "drop --landscape" in both.stderr
    for result in (missing, other, both):
        assert "Traceback" not in result.stderr


def _checkpoint_at_least(folder, iteration: int) -> bool:
    """Whether seed 0's checkpoint in ``folder`` has reached ``iteration``."""
    for path in folder.glob("*-seed0.ckpt.npz"):
        try:
            with np.load(path) as data:
                return json.loads(str(data["meta"]))["next"] >= iteration
        except (OSError, ValueError, KeyError, EOFError):
            return False  # being replaced
    return False  # not there yet
