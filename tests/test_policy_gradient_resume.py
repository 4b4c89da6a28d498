"""TRPO and PPO behind the same orchestration as the evolution strategies: registered with them,
checkpointed as ask/tell runs are, and a run killed mid-run resumes to the record it would have
made (``optimizers.policy_gradient.train``, ``sigmascope.orchestration``)."""

import json

import numpy as np
import pytest
from killed_runs import killed_after, sigmascope
from record_checks import assert_same_record

from sigmascope import cli, landscapes, optimizers, orchestration
from sigmascope.optimizers import registry
from sigmascope.optimizers.backends import LocalBackend
from sigmascope.optimizers.checkpoint import CheckpointError
from sigmascope.optimizers.policy_gradient.methods import PPO, TRPO
from sigmascope.orchestration import RunPlan, checkpoint_path, run_id

SMALL_TRPO = TRPO(timesteps_per_batch=128, environments=2)


def interrupted_at(done_at: int):
    def progress(done, total):
        if done == done_at:
            raise KeyboardInterrupt

    return progress


@pytest.mark.parametrize("spec", ["jax:CartPole-v1", "gym:Pendulum-v1", "gym:InvertedPendulum-v5", "pendulum-swingup",
                                  "humanoid-200"])
def test_a_trpo_run_interrupted_and_resumed_gives_the_uninterrupted_record(tmp_path, spec):
    """Compiled environments (jax:), gymnasium's classic control and MuJoCo envs, the MuJoCo rig
    and the humanoid: the episodes running at the checkpoint continue where they were."""
    whole = optimizers.train(SMALL_TRPO, landscapes.get(spec), 4, seed=3)
    checkpoint = tmp_path / "run.ckpt.npz"
    with pytest.raises(KeyboardInterrupt):
        optimizers.train(SMALL_TRPO, landscapes.get(spec), 4, seed=3, checkpoint=checkpoint, checkpoint_every=1,
                         progress=interrupted_at(2))
    assert checkpoint.is_file()
    resumed = optimizers.train(SMALL_TRPO, landscapes.get(spec), 4, seed=3, checkpoint=checkpoint)
    assert resumed.run["resumed_at"] == 2
    assert_same_record(whole, resumed)
    assert resumed.run["env_steps"] == whole.run["env_steps"] == [128, 256, 384, 512]
    assert resumed.run["log_std"] == whole.run["log_std"]


def test_a_ppo_run_resumes_with_its_return_statistics(tmp_path):
    """The return normalization's running state (each environment's discounted return, the
    running mean, variance and count) is in the checkpoint: a resumed run scales its rewards as
    the uninterrupted one did, so the records are equal; with the count in the checkpoint set back
    to its start the resumed run's updates differ (the statistics are read, not recomputed)."""
    ppo = PPO(nsteps=128, nminibatches=4, noptepochs=2, environments=2)
    landscape = landscapes.get("jax:Pendulum-v1", {"hidden": [4], "squash": False, "episode_steps": 50})
    whole = optimizers.train(ppo, landscape, 4, seed=3)
    checkpoint = tmp_path / "run.ckpt.npz"
    with pytest.raises(KeyboardInterrupt):
        optimizers.train(ppo, landscape, 4, seed=3, checkpoint=checkpoint, checkpoint_every=1,
                         progress=interrupted_at(2))
    with np.load(checkpoint) as data:
        arrays = dict(data)
    counts = [name for name, value in arrays.items() if name.startswith("leaf.") and value.shape == ()
              and float(value) == pytest.approx(1e-4 + 2 * 128)]
    assert len(counts) == 1  # the return statistics' count after two batches of 128 transitions
    np.savez(tmp_path / "reset.ckpt.npz", **{**arrays, counts[0]: np.asarray(1e-4)})
    resumed = optimizers.train(ppo, landscape, 4, seed=3, checkpoint=checkpoint)
    assert resumed.run["resumed_at"] == 2
    assert_same_record(whole, resumed)
    reset = optimizers.train(ppo, landscape, 4, seed=3, checkpoint=tmp_path / "reset.ckpt.npz")
    assert not np.array_equal(reset.final_mean, whole.final_mean)


def test_a_checkpoint_of_another_run_or_a_crafted_one_is_refused(tmp_path):
    checkpoint = tmp_path / "run.ckpt.npz"
    task = landscapes.get("jax:CartPole-v1")
    with pytest.raises(KeyboardInterrupt):
        optimizers.train(SMALL_TRPO, task, 4, seed=3, checkpoint=checkpoint, checkpoint_every=1,
                         progress=interrupted_at(2))
    with pytest.raises(CheckpointError, match="belongs to another run"):
        optimizers.train(SMALL_TRPO, task, 4, seed=4, checkpoint=checkpoint)
    with np.load(checkpoint) as data:
        arrays = dict(data)
    meta = json.loads(str(arrays["meta"]))
    meta["env_steps"] = [128, 64]  # not growing
    arrays["meta"] = np.asarray(json.dumps(meta))
    np.savez(checkpoint, **arrays)
    with pytest.raises(CheckpointError, match="env_steps"):
        optimizers.train(SMALL_TRPO, task, 4, seed=3, checkpoint=checkpoint)


def test_trpo_and_ppo_are_registered_with_the_other_optimizers(capsys):
    assert {"trpo", "ppo"} <= set(registry.names())
    assert registry.names("policy-gradient") == ["ppo", "trpo"]
    assert "trpo" not in registry.names("ask-tell") and "openai-es" in registry.names("ask-tell")
    assert optimizers.resolve("trpo") is TRPO and optimizers.PPO is PPO
    assert {"TRPO", "PPO", "train", "OpenES", "run"} <= set(dir(optimizers))
    assert cli.main(["list"]) == 0
    listed = capsys.readouterr().out.split("optimizers:")[1]
    assert "  trpo " in listed and "  ppo " in listed and "  openai-es " in listed


def test_the_settings_are_flags_and_checked():
    with pytest.raises(optimizers.OptimizerError, match="max_kl must be a finite number > 0"):
        TRPO(max_kl=0.0)
    with pytest.raises(optimizers.OptimizerError, match="gamma must be a finite number in \\(0, 1\\]"):
        PPO(gamma=1.5)
    with pytest.raises(optimizers.OptimizerError, match="does not split into 32 minibatches"):
        PPO(nsteps=100, environments=1)
    with pytest.raises(optimizers.OptimizerError, match="smaller than its value minibatch"):
        TRPO(timesteps_per_batch=32)
    assert TRPO().population_size_for(10) == 1024 and PPO(environments=4).steps_per_environment == 512


def test_orchestration_routes_trpo_to_its_driver_and_resumes_it(tmp_path):
    """A plan of trpo runs as ES plans do: checkpointed per seed, resumed by running it again."""
    def plan(out):
        return RunPlan(landscape="jax:CartPole-v1", optimizer=SMALL_TRPO, seeds=(0, 1), iterations=4, out=out,
                       run_id=run_id({"trpo": SMALL_TRPO.config()}), checkpoint_every=1)

    saved = []

    def keep(record, path):
        saved.append(record)

    class Interrupting(orchestration.Reporter):
        def seed(self, seed):
            return interrupted_at(3) if seed == 1 else None

    whole = []
    orchestration.execute(plan(tmp_path / "whole"), [0, 1], LocalBackend(), lambda r, p: whole.append(r))
    cut = plan(tmp_path / "cut")
    with pytest.raises(KeyboardInterrupt):
        orchestration.execute(cut, [0, 1], LocalBackend(), keep, Interrupting())
    assert [r.seed for r in saved] == [0] and checkpoint_path(cut, 1).is_file()
    assert orchestration.finished_seeds(cut, landscapes.get("jax:CartPole-v1")) == {0}
    orchestration.execute(cut, [1], LocalBackend(), keep)
    assert saved[1].run["runner"] == "policy-gradient" and saved[1].run["resumed_at"] == 3
    assert not checkpoint_path(cut, 1).exists()
    for a, b in zip(whole, saved):
        assert_same_record(a, b)


def test_sigkill_mid_trpo_run_then_run_resume_gives_the_uninterrupted_record(tmp_path):
    """The command line: `sigmascope run --optimizer trpo` killed with SIGKILL after a few
    checkpoints; `run --resume DIR` finishes it to the record of a run never killed."""
    flags = ["--landscape", "jax:CartPole-v1", "--optimizer", "trpo", "--timesteps-per-batch", "128",
             "--environments", "2", "--iterations", "400", "--seed", "0", "--checkpoint-every", "2"]
    killed, whole = tmp_path / "killed", tmp_path / "whole"
    assert killed_after(flags, killed, 4)[0], "no checkpoint in time"
    assert not optimizers.find_records([killed])
    resumed = sigmascope("run", "--resume", str(killed), timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    uninterrupted = sigmascope("run", *flags, "--out", str(whole), timeout=600)
    assert uninterrupted.returncode == 0, uninterrupted.stderr
    (first,), (second,) = (optimizers.find_records([folder]) for folder in (killed, whole))
    a, b = optimizers.RunRecord.load(first), optimizers.RunRecord.load(second)
    assert_same_record(a, b)
    assert a.run["resumed_at"] >= 4 and "resumed_at" not in b.run
