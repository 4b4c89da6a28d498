"""Warm starts (issue 37, item 2): ``run --theta FILE`` and ``start=FILE`` in the API start every
seed of every driver (fused, ask/tell, policy-gradient) from the policy in FILE. The record says
so (``run.warm_start``: the file's name and sha256; the array ``start``), the first mean a record
holds is theta itself, the CLI's record is the API's, seeds differ only in their noise, bad files
are one line and exit 2 before any run, ``--resume`` starts from the theta the run began with,
and records with a malformed warm start are refused in one line."""

import hashlib
import io
import json
import zipfile

import numpy as np
import pytest
from killed_runs import killed_after, sigmascope
from needed_tools import require
from record_checks import assert_same_record

from sigmascope import cli, landscapes, optimizers
from sigmascope.optimizers import RecordError, RunRecord, warm_start
from sigmascope.util import extras
from tests.cli_checks import one_line_exit_2

THETA = np.array([0.3, -0.2])  # on the donut: off its start (0.5, 0.5), inside its box


def sha256(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def records(folder) -> dict[int, RunRecord]:
    """The records in ``folder`` by seed."""
    return {record.seed: record for record in map(RunRecord.load, sorted(folder.glob("*.run.npz")))}



@pytest.fixture
def policy(tmp_path, monkeypatch):
    """A folder holding only policy.npy, the working directory of the test."""
    monkeypatch.chdir(tmp_path)
    np.save(tmp_path / "policy.npy", THETA)
    return tmp_path / "policy.npy"


def check_warm(record: RunRecord, theta, file) -> None:
    """The record began at theta and says where theta came from."""
    np.testing.assert_array_equal(record.arrays["mean"][0], theta)  # the first mean evaluated
    np.testing.assert_array_equal(record.arrays["start"], theta)
    assert record.run["warm_start"] == {"source": file.name, "sha256": sha256(file)}


def test_fused_run_starts_every_seed_at_theta_and_matches_the_api(policy, capsys):
    argv = ["run", "--landscape", "donut", "--optimizer", "es", "--sigma", "0.1", "--iterations", "4",
            "--seeds", "0-1", "--theta", "policy.npy", "--out", "out"]
    assert cli.main(argv) == 0, capsys.readouterr().err
    found = records(policy.parent / "out")
    assert sorted(found) == [0, 1] and all(r.run["runner"] == "fused" for r in found.values())
    for record in found.values():
        check_warm(record, THETA, policy)
    # Seeds differ in their noise only: the same start, other candidates, other means after it.
    assert not np.array_equal(found[0].arrays["mean"][1], found[1].arrays["mean"][1])
    es = optimizers.OpenES(sigma=0.1)
    api = optimizers.run_fused(es, landscapes.get("donut"), 4, seeds=[0, 1], starts="policy.npy")
    cold = optimizers.run_fused(es, landscapes.get("donut"), 4, seeds=[0, 1], starts=[THETA] * 2)
    for seed in (0, 1):
        assert_same_record(found[seed], api[seed])
        assert found[seed].run["warm_start"] == api[seed].run["warm_start"]
        # The independent reference: a run from the same point given as an array, no warm start.
        assert "start" not in cold[seed].arrays and "warm_start" not in cold[seed].run
        for name in ("mean", "fitness", "expected_fitness", "final_mean"):
            np.testing.assert_array_equal(found[seed].arrays[name], cold[seed].arrays[name], err_msg=name)


def test_ask_tell_run_matches_the_api_and_resume_keeps_the_start(policy, capsys):
    argv = ["run", "--landscape", "donut", "--optimizer", "cma-es", "--sigma", "0.1", "--iterations", "6",
            "--seeds", "0-1", "--theta", "policy.npy", "--out", "out"]
    assert cli.main(argv) == 0, capsys.readouterr().err
    out = policy.parent / "out"
    first = records(out)
    assert all(r.run["runner"] == "ask-tell" for r in first.values())
    for seed, record in first.items():
        check_warm(record, THETA, policy)
        api = optimizers.run(optimizers.CMAES(sigma=0.1), landscapes.get("donut"), 6, seed=seed, start=policy)
        assert_same_record(record, api)
    assert not np.array_equal(first[0].final_mean, first[1].final_mean)
    # The policy file goes away (or changes): the resumed run still starts from the theta it began with.
    digest = sha256(policy)
    np.save(policy, np.zeros(2))
    next(out.glob("*seed1.run.npz")).unlink()
    assert cli.main(["run", "--resume", "out"]) == 0, capsys.readouterr().err
    assert "1 of 2 run(s) already finished" in capsys.readouterr().out
    again = records(out)[1]
    assert again.run["warm_start"] == {"source": "policy.npy", "sha256": digest}
    np.testing.assert_array_equal(again.arrays["start"], THETA)
    assert_same_record(again, first[1])
    # A cold run of the same arguments into the same folder is another run, with its own records.
    assert cli.main([a for a in argv if a not in ("--theta", "policy.npy")]) == 0
    assert "already finished" not in capsys.readouterr().out
    assert len(list(out.glob("*.run.npz"))) == 4


def test_a_killed_warm_run_resumes_from_its_checkpoint_at_the_same_start(policy):
    out = policy.parent / "out"
    flags = ["--landscape", "donut", "--optimizer", "cma-es", "--iterations", "600", "--checkpoint-every", "3",
             "--theta", "policy.npy"]
    reached, _ = killed_after(flags, out, 3)
    assert reached and not list(out.glob("*.run.npz"))
    np.testing.assert_array_equal(np.load(out / "start.npy"), THETA)
    np.save(policy, np.ones(2))  # changed since: the run resumes from what it began with
    finished = sigmascope("run", "--resume", str(out), timeout=300)
    assert finished.returncode == 0, finished.stderr
    (record,) = records(out).values()
    assert record.run["resumed_at"] >= 3
    np.testing.assert_array_equal(record.arrays["start"], THETA)
    np.save(policy, THETA)
    assert record.run["warm_start"]["sha256"] == sha256(policy)
    assert_same_record(record, optimizers.run(optimizers.CMAES(), landscapes.get("donut"), 600, start=policy))


@pytest.mark.slow
def test_trpo_starts_its_policy_at_theta(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    landscape = landscapes.get("jax:CartPole-v1")
    theta = np.random.default_rng(1).normal(0.0, 0.1, landscape.dimension)
    np.save("policy.npy", theta)
    argv = ["run", "--landscape", "jax:CartPole-v1", "--optimizer", "trpo", "--timesteps-per-batch", "128",
            "--environments", "2", "--iterations", "1", "--theta", "policy.npy", "--out", "out"]
    assert cli.main(argv) == 0, capsys.readouterr().err
    (record,) = records(tmp_path / "out").values()
    assert record.run["runner"] == "policy-gradient"
    check_warm(record, theta, tmp_path / "policy.npy")  # mean[0]: the policy's parameters before its update
    assert not np.array_equal(record.final_mean, theta)  # and then it trained
    trpo = optimizers.TRPO(timesteps_per_batch=128, environments=2)
    assert_same_record(record, optimizers.train(trpo, landscape, 1, seed=0, start="policy.npy"))


def test_a_gym_task_starts_at_theta(tmp_path, monkeypatch, capsys):
    require(not extras.missing("gym"), "the gym extra", "pip install -e '.[gym]'")
    monkeypatch.chdir(tmp_path)
    dimension = landscapes.get("gym:CartPole-v1").dimension
    theta = np.linspace(-0.5, 0.5, dimension)
    np.save("policy.npy", theta)
    assert cli.main(["run", "--landscape", "gym:CartPole-v1", "--optimizer", "es", "--population", "4",
                     "--iterations", "2", "--theta", "policy.npy", "--out", "out"]) == 0, capsys.readouterr().err
    (record,) = records(tmp_path / "out").values()
    check_warm(record, theta, tmp_path / "policy.npy")


def bad_files(folder) -> dict[str, str]:
    """File name -> what its one-line refusal says."""
    np.save(folder / "three.npy", np.zeros(3))
    np.save(folder / "nan.npy", np.array([0.0, np.nan]))
    np.save(folder / "inf.npy", np.array([np.inf, 0.0]))
    np.save(folder / "matrix.npy", np.zeros((1, 2)))
    np.save(folder / "object.npy", np.array([{}, {}], dtype=object), allow_pickle=True)
    np.save(folder / "complex.npy", np.zeros(2, dtype=complex))
    (folder / "text.npy").write_text("0.3 -0.2\n")
    (folder / "a-folder").mkdir()
    return {"three.npy": "shape [2]", "nan.npy": "finite", "inf.npy": "finite", "matrix.npy": "shape [2]",
            "object.npy": "only plain numbers", "complex.npy": "only plain numbers", "text.npy": "header",
            "missing.npy": "does not exist", "a-folder": "not a file"}


@pytest.mark.parametrize("name", ["three.npy", "nan.npy", "inf.npy", "matrix.npy", "object.npy", "complex.npy",
                                  "text.npy", "missing.npy", "a-folder"])
def test_a_bad_theta_is_one_line_and_exit_2_before_any_run(tmp_path, monkeypatch, capsys, name):
    monkeypatch.chdir(tmp_path)
    expected = bad_files(tmp_path)[name]
    line = one_line_exit_2(capsys, ["run", "--landscape", "donut", "--optimizer", "es", "--iterations", "3",
                                    "--theta", name, "--out", "out"])
    assert name in line and expected in line, line
    assert not (tmp_path / "out").exists()  # refused before anything was made


def test_the_api_refuses_the_same_starts(tmp_path):
    bad_files(tmp_path)
    donut = landscapes.get("donut")
    with pytest.raises(optimizers.OptimizerError, match="finite"):
        optimizers.run(optimizers.OpenES(), donut, 2, start=tmp_path / "nan.npy")
    with pytest.raises(optimizers.OptimizerError, match=r"shape \[2\]"):
        optimizers.run_fused(optimizers.OpenES(), donut, 2, starts=str(tmp_path / "three.npy"))
    with pytest.raises(optimizers.OptimizerError, match="takes 2"):
        optimizers.run(optimizers.OpenES(), donut, 2, start=warm_start.WarmStart(np.zeros(3), "x.npy", "0" * 64))
    with pytest.raises(optimizers.OptimizerError, match="finite"):
        warm_start.WarmStart(np.array([1.0, np.inf]), "x.npy", "0" * 64)


def test_resume_refuses_a_missing_or_damaged_start_and_a_new_theta(policy, capsys):
    argv = ["run", "--landscape", "donut", "--optimizer", "es", "--iterations", "2", "--theta", "policy.npy",
            "--out", "out"]
    assert cli.main(argv) == 0
    capsys.readouterr()
    kept = policy.parent / "out" / "start.npy"
    np.testing.assert_array_equal(np.load(kept), THETA)
    assert "--theta" in one_line_exit_2(capsys, ["run", "--resume", "out", "--theta", "policy.npy"])
    np.save(kept, np.zeros(5))
    assert "start.npy" in one_line_exit_2(capsys, ["run", "--resume", "out"])
    np.save(kept, np.array([np.nan, 0.0]))
    assert "finite" in one_line_exit_2(capsys, ["run", "--resume", "out"])
    kept.unlink()
    assert "start.npy" in one_line_exit_2(capsys, ["run", "--resume", "out"])
    saved = json.loads((policy.parent / "out" / "run.json").read_text())
    for changes in ({"theta_sha256": "not a digest"}, {"theta_sha256": None}, {"theta": ["policy.npy"]}):
        (policy.parent / "out" / "run.json").write_text(json.dumps({**saved, **changes}))
        assert "run.json" in one_line_exit_2(capsys, ["run", "--resume", "out"])


def warm_record(tmp_path):
    record = optimizers.run_fused(optimizers.OpenES(sigma=0.1), landscapes.get("donut"), 2,
                                  starts=warm_start.WarmStart(THETA, "policy.npy", "ab" * 32))[0]
    return record.save(tmp_path / "warm")


def rewritten(source, target, edit_header=None, start=None, drop_start=False):
    """``source`` with its record.json edited and its start member replaced (or dropped)."""
    with zipfile.ZipFile(source) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    header = json.loads(members["record.json"])
    if start is not None:
        buffer = io.BytesIO()
        np.lib.format.write_array(buffer, start)
        members["start.npy"] = buffer.getvalue()
        header["arrays"]["start"].update(shape=list(start.shape), dtype=str(start.dtype))
    if drop_start:
        del members["start.npy"], header["arrays"]["start"]
    if edit_header is not None:
        edit_header(header)
    members["record.json"] = json.dumps(header).encode()
    with zipfile.ZipFile(target, "w", zipfile.ZIP_STORED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return target


HOSTILE = {
    "start-of-another-size": ({"start": np.zeros(3)}, "start must have the mean's dimension"),
    "start-not-finite": ({"start": np.array([np.nan, 0.0])}, "not finite"),
    "start-of-integers": ({"start": np.zeros(2, dtype=np.int64)}, "floats"),
    "start-without-warm-start": ({"edit_header": lambda h: h["run"].pop("warm_start")}, "the array start without"),
    "warm-start-without-start": ({"drop_start": True}, "run.warm_start without"),
    "sha256-not-hex": ({"edit_header": lambda h: h["run"]["warm_start"].update(sha256="x" * 64)}, "sha256"),
    "source-a-number": ({"edit_header": lambda h: h["run"]["warm_start"].update(source=7)}, "source"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_a_record_with_a_malformed_warm_start_is_refused_in_one_line(tmp_path, capsys, case):
    source = warm_record(tmp_path)
    assert RunRecord.load(source).run["warm_start"]["source"] == "policy.npy"  # the valid one opens
    changes, message = HOSTILE[case]
    path = rewritten(source, tmp_path / f"{case}.run.npz", **changes)
    with pytest.raises(RecordError, match=message) as refused:
        RunRecord.load(path)
    assert str(path) in str(refused.value) and "\n" not in str(refused.value)
    assert message in one_line_exit_2(capsys, ["inspect", str(path)])


def test_a_cold_run_records_no_warm_start(tmp_path):
    record = optimizers.run(optimizers.OpenES(), landscapes.get("donut"), 2, start=THETA)  # as the recipes pass it
    assert "start" not in record.arrays and "warm_start" not in record.run
    assert "warm_start" not in RunRecord.load(record.save(tmp_path / "cold")).run
