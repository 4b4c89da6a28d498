"""rerun recordings of runs, read back with rerun's own reader (``rerun.chunk.RrdReader``)."""

import socket
import subprocess
import sys

import numpy as np
import pytest

from sigmascope import cli, landscapes
from sigmascope.optimizers import OpenES, run
from sigmascope.viewer import rerun_log


def _chunks(path):
    from rerun.chunk import RrdReader

    by_entity: dict[str, list] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        by_entity.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return by_entity


def _column(batches, name):
    """A column of every batch of one entity, in time order of ``index``."""
    return [value for batch in batches for value in batch.column(name).to_pylist()]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rerun")
    donut = run(OpenES(sigma=0.1, population_size=10), landscapes.get("donut"), 30, seed=2, population_every=10)
    pendulum = run(OpenES(sigma=0.01, population_size=4), landscapes.get("pendulum-swingup-tanh"), 2, seed=0)
    path = rerun_log.write([donut, pendulum], folder / "runs.rrd")
    return path, donut, pendulum


def test_scalars_of_every_iteration_come_back(recorded):
    path, donut, _ = recorded
    chunks = _chunks(path)
    entity = f"/runs/{rerun_log.run_name(donut)}"
    assert rerun_log.run_name(donut) == "openai-es_sigma_0.1_seed_2"
    for key in ("fitness", "expected_fitness", "sigma", "evaluations"):
        batches = chunks[f"{entity}/{key}"]
        assert _column(batches, "iteration") == list(range(30))
        values = np.array([v[0] for v in _column(batches, "Scalars:scalars")])
        np.testing.assert_allclose(values, np.asarray(getattr(donut, key), dtype=float))


def test_the_mean_the_population_and_the_landscape_image(recorded):
    path, donut, _ = recorded
    chunks = _chunks(path)
    entity = f"/runs/{rerun_log.run_name(donut)}"
    means = _column(chunks[f"{entity}/mean"], "Points2D:positions")
    np.testing.assert_allclose(np.array([m[0] for m in means]), donut.mean_trajectory, rtol=1e-6, atol=1e-7)
    assert _column(chunks[f"{entity}/population"], "iteration") == [0, 10, 20]
    population = np.array(_column(chunks[f"{entity}/population"], "Points2D:positions"))
    np.testing.assert_allclose(population, donut.population, rtol=1e-6, atol=1e-7)
    image = chunks["/landscapes/donut/fitness"]
    assert len(image) == 1 and image[0].num_rows == 1  # static: logged once


def test_a_mujoco_run_replays_its_final_policy_as_body_transforms(recorded):
    path, _, pendulum = recorded
    chunks = _chunks(path)
    entity = f"/runs/{rerun_log.run_name(pendulum)}/episode"
    episode = landscapes.get("pendulum-swingup-tanh").rollout(pendulum.final_mean)
    arm = chunks[f"{entity}/arm"]
    translation = np.array([t[0] for t in _column(arm, "Transform3D:translation")])
    np.testing.assert_allclose(translation, episode["xpos"][:, 1], atol=1e-6)
    quaternion = np.array([q[0] for q in _column(arm, "Transform3D:quaternion")])  # rerun's order: x, y, z, w
    np.testing.assert_allclose(quaternion[:, [3, 0, 1, 2]], episode["xquat"][:, 1], atol=1e-6)
    rewards = np.array([r[0] for r in _column(chunks[f"{entity}/reward"], "Scalars:scalars")])
    np.testing.assert_allclose(rewards.sum(), pendulum.final_fitness, rtol=1e-9)  # fitness = -cost = sum of rewards
    assert f"{entity}/world" not in chunks  # MuJoCo's world body does not move


def test_the_commands_write_recordings_and_refuse_an_absent_viewer(tmp_path, capsys):
    out = tmp_path / "runs"
    assert cli.main(["run", "--landscape", "donut", "--optimizer", "es", "--iterations", "5", "--seeds", "0-1",
                     "--out", str(out), "--rerun", str(tmp_path / "live.rrd")]) == 0
    assert {"/runs/openai-es_sigma_0.1_seed_0/fitness", "/runs/openai-es_sigma_0.1_seed_1/fitness"} <= set(
        _chunks(tmp_path / "live.rrd"))
    assert cli.main(["rerun", str(out), "--out", str(tmp_path / "again.rrd")]) == 0
    assert "2 runs" in capsys.readouterr().out
    with socket.socket() as probe:  # a port nobody listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    result = subprocess.run([sys.executable, "-m", "sigmascope", "rerun", str(out), "--out", str(tmp_path / "x.rrd"),
                             "--connect", f"rerun+http://127.0.0.1:{port}/proxy"], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2 and "no rerun viewer listens at" in result.stderr, result.stderr


def test_writing_a_recording_opens_no_server(tmp_path):
    import psutil

    record = run(OpenES(sigma=0.1, population_size=4), landscapes.get("donut"), 3)
    before = {c.laddr for c in psutil.Process().net_connections(kind="inet") if c.status == psutil.CONN_LISTEN}
    rerun_log.write([record], tmp_path / "one.rrd")
    after = {c.laddr for c in psutil.Process().net_connections(kind="inet") if c.status == psutil.CONN_LISTEN}
    assert after == before
