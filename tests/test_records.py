"""Run records: round trip, no pickle, atomic writes, and one clear error for bad files."""

import io
import json
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sigmascope import landscapes, optimizers
from sigmascope.optimizers import RecordError, RunRecord, records


@pytest.fixture(scope="module")
def record():
    es = optimizers.OpenES(sigma=0.1, population_size=6, learning_rate=0.01)
    return optimizers.run_fused(es, landscapes.get("donut"), 12, seeds=[4], population_every=5)[0]


def test_round_trip_keeps_everything(tmp_path, record):
    path = record.save(tmp_path / "run")
    assert path.name == "run.run.npz"
    loaded = RunRecord.load(path)
    assert loaded.landscape == record.landscape and loaded.optimizer == record.optimizer
    assert loaded.seed == 4 and loaded.final_fitness == record.final_fitness
    assert set(loaded.arrays) == set(record.arrays)
    for key, value in record.arrays.items():
        np.testing.assert_array_equal(loaded.arrays[key], value)
    assert loaded.population.shape == (3, 6, 2)
    np.testing.assert_array_equal(loaded.population_iterations, [0, 5, 10])


def test_file_describes_itself_without_pickle(tmp_path, record):
    path = record.save(tmp_path / "run")
    with zipfile.ZipFile(path) as archive:
        header = json.loads(archive.read("record.json"))
        names = set(archive.namelist())
    assert header["format"] == "sigmascope-run-record" and header["version"] == records.VERSION
    assert header["optimizer"]["sigma"] == 0.1 and header["optimizer"]["iterations"] == 12
    for name, info in header["arrays"].items():
        assert f"{name}.npy" in names and info["description"]
    # numpy reads it too, with pickle disabled.
    with np.load(path, allow_pickle=False) as plain:
        np.testing.assert_array_equal(plain["mean"], record.mean)


def test_summary_fields(record):
    summary = record.summary()
    for key in ("landscape", "optimizer", "config", "seed", "final_mean", "final_fitness",
                "final_expected_fitness", "evaluations", "mean_trajectory", "history"):
        assert key in summary
    config = summary["config"]
    for key in ("sigma", "learning_rate", "momentum", "population_size", "iterations"):
        assert key in config
    assert len(summary["mean_trajectory"]) == 13  # start, 11 intermediate means, final mean
    assert summary["mean_trajectory"][0] == list(landscapes.get("donut").start)
    assert summary["evaluations"] == 72 and summary["history"]["evaluations"][0] == 6
    json.dumps(summary, allow_nan=False)  # strict JSON


def test_crash_while_writing_leaves_the_old_record(tmp_path, record, monkeypatch):
    path = record.save(tmp_path / "run")
    original = path.read_bytes()

    def explode(*args, **kwargs):
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(np.lib.format, "write_array", explode)
    with pytest.raises(OSError, match="simulated"):
        record.save(path)
    assert path.read_bytes() == original
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left behind


def test_inconsistent_data_is_never_written(tmp_path, record):
    bad = dict(record.arrays)
    bad["fitness"] = bad["fitness"][:-1]
    with pytest.raises(RecordError, match="fitness must have shape"):
        RunRecord(record.landscape, record.optimizer, record.seed, bad, record.final_fitness, 0.0)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda p: p.write_bytes(b"not a zip file at all"), "not a readable run record"),
        (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), "not a readable run record"),
        (lambda p: p.write_bytes(b""), "not a readable run record"),
    ],
)
def test_corrupt_files_give_one_clear_error(tmp_path, record, damage, message):
    path = record.save(tmp_path / "run")
    damage(path)
    with pytest.raises(RecordError, match=message):
        RunRecord.load(path)


def _rewrite_header(path, change):
    with zipfile.ZipFile(path) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    header = json.loads(members["record.json"])
    change(header)
    members["record.json"] = json.dumps(header).encode()
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)


def test_unknown_version_and_foreign_files_are_refused(tmp_path, record):
    path = record.save(tmp_path / "run")
    _rewrite_header(path, lambda h: h.update(version=99))
    with pytest.raises(RecordError, match="version 99; this sigmascope reads version 1"):
        RunRecord.load(path)
    _rewrite_header(path, lambda h: h.update(format="something-else"))
    with pytest.raises(RecordError, match="not a sigmascope run record"):
        RunRecord.load(path)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.arange(3))
    with pytest.raises(RecordError):
        RunRecord.load(other)
    with pytest.raises(RecordError, match="no such file"):
        RunRecord.load(tmp_path / "missing.run.npz")


def test_find_records_expands_folders(tmp_path, record):
    a = record.save(tmp_path / "a" / "one")
    b = record.save(tmp_path / "a" / "deeper" / "two")
    assert records.find_records([tmp_path]) == sorted([a, b])


def test_ask_tell_and_fused_keep_the_same_populations():
    es = optimizers.OpenES(sigma=0.1, population_size=6, learning_rate=0.01)
    donut = landscapes.get("donut")
    fused = optimizers.run_fused(es, donut, 12, seeds=[4], population_every=5)[0]
    stepwise = optimizers.run(es, donut, 12, seed=4, population_every=5)
    np.testing.assert_array_equal(fused.population_iterations, stepwise.population_iterations)
    np.testing.assert_allclose(fused.population, stepwise.population, rtol=1e-12)
    np.testing.assert_allclose(fused.population_fitness, stepwise.population_fitness, rtol=1e-12)


def test_non_finite_final_values_round_trip(tmp_path, record):
    nan_record = RunRecord(record.landscape, record.optimizer, record.seed, record.arrays, float("nan"), float("nan"))
    loaded = RunRecord.load(nan_record.save(tmp_path / "nan"))
    assert np.isnan(loaded.final_fitness) and np.isnan(loaded.final_expected_fitness)


def test_records_are_readable_by_others(tmp_path, record):
    import os
    import stat

    old = os.umask(0o022)
    try:
        path = record.save(tmp_path / "shared")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def test_keeping_every_kth_mean():
    es = optimizers.OpenES(sigma=0.1, population_size=6, learning_rate=0.01)
    donut = landscapes.get("donut")
    full = optimizers.run_fused(es, donut, 12, seeds=[2])[0]
    fused = optimizers.run_fused(es, donut, 12, seeds=[2], mean_every=5)[0]
    stepwise = optimizers.run(es, donut, 12, seed=2, mean_every=5)
    for thinned in (fused, stepwise):
        np.testing.assert_array_equal(thinned.mean_iterations, [0, 5, 10])
        np.testing.assert_allclose(thinned.mean, full.mean[[0, 5, 10]], rtol=1e-12)
        np.testing.assert_allclose(thinned.final_mean, full.final_mean, rtol=1e-12)
        np.testing.assert_allclose(thinned.fitness, full.fitness, rtol=1e-12)
    np.testing.assert_array_equal(fused.final_mean, full.final_mean)
    assert len(fused.summary()["mean_trajectory"]) == 4  # three kept means and the final one
    with pytest.raises(optimizers.OptimizerError, match="mean_every"):
        optimizers.run_fused(es, donut, 5, mean_every=0)


def test_a_record_refuses_means_that_do_not_fit(record):
    bad = dict(record.arrays)
    bad["mean"] = bad["mean"][:3]
    with pytest.raises(RecordError, match="one row per iteration"):
        RunRecord(record.landscape, record.optimizer, record.seed, bad, 0.0, 0.0)


def _rewrite_member(path, name, data, header_change=None, compress=zipfile.ZIP_STORED):
    """Replace one member (and optionally record.json's description) as a hostile writer would."""
    with zipfile.ZipFile(path) as archive:
        members = {member: archive.read(member) for member in archive.namelist()}
    members[name] = data
    if header_change:
        header = json.loads(members["record.json"])
        header_change(header)
        members["record.json"] = json.dumps(header).encode()
    with zipfile.ZipFile(path, "w") as archive:
        for member, content in members.items():
            archive.writestr(member, content, compress_type=compress if member == name else zipfile.ZIP_STORED)


def _npy_header(shape, dtype="<f8") -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buffer.getvalue()


def _refused_without_allocating(path, message):
    tracemalloc.start()
    try:
        with pytest.raises(RecordError, match=message):
            RunRecord.load(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 20 * 2**20  # bytes: the claimed 2 GB were never asked for


def test_a_member_claiming_250_million_values_is_refused_before_it_is_read(tmp_path, record):
    path = record.save(tmp_path / "run")
    claimed = (250_000_000,)
    # The .npy header lies, record.json tells the truth: refused on the header, before the data.
    _rewrite_member(path, "fitness.npy", _npy_header(claimed) + b"\0" * 2_000_000)
    _refused_without_allocating(path, "fitness.* holds float64\\[250000000\\], not the float64 of shape")
    # Both lie, consistently: the member cannot hold what they claim.
    fitness = _npy_header(claimed) + b"\0" * 2_000_000

    def claim(header):
        for name in ("fitness", "expected_fitness", "sigma", "evaluations", "wall_time", "nonfinite"):
            header["arrays"][name]["shape"] = list(claimed)
        header["arrays"]["mean"]["shape"] = [claimed[0], 2]

    _rewrite_member(path, "fitness.npy", fitness, claim)
    _refused_without_allocating(path, r"of shape \[250000000\] expected")


def test_declared_shapes_that_do_not_fit_together_and_compressed_members_are_refused(tmp_path, record):
    path = record.save(tmp_path / "run")
    _rewrite_header(path, lambda h: h["arrays"]["sigma"].update(shape=[3]))
    with pytest.raises(RecordError, match="declares arrays that do not fit together: sigma must have shape"):
        RunRecord.load(path)
    path = record.save(tmp_path / "run")
    with zipfile.ZipFile(path) as archive:
        fitness = archive.read("fitness.npy")
    _rewrite_member(path, "fitness.npy", fitness, compress=zipfile.ZIP_DEFLATED)
    with pytest.raises(RecordError, match="compressed; this kind of file stores its members uncompressed"):
        RunRecord.load(path)
    path = record.save(tmp_path / "run")
    _rewrite_header(path, lambda h: h["arrays"]["sigma"].update(dtype="object"))
    with pytest.raises(RecordError, match="records hold plain numbers only"):
        RunRecord.load(path)


def test_a_record_prints_as_one_short_line(record):
    text = repr(record)
    assert text == (f"RunRecord(landscape='donut', optimizer='openai-es', seed=4, iterations=12, "
                    f"final_fitness={record.final_fitness:.6g})")
    assert str(record) == text


FIXTURE = Path(__file__).parent / "data" / "records-v1" / "donut-openai-es-seed3.run.npz"


def test_a_record_written_before_the_namespace_change_still_loads_and_replays():
    """The file was written by sigmascope 0.1.0 (six top-level packages); it names no modules,
    so nothing needs mapping, and its landscape is rebuilt and re-evaluated identically."""
    loaded = RunRecord.load(FIXTURE)
    assert loaded.run["sigmascope"] == "0.1.0" and loaded.seed == 3 and loaded.iterations == 25
    assert loaded.population.shape == (5, 8, 2)
    donut = landscapes.for_record(loaded)
    np.testing.assert_allclose(donut.fitness(loaded.final_mean[None]), [loaded.final_fitness], rtol=1e-12)
    # and the same configuration today makes the same run, bit for bit
    es = optimizers.OpenES(**{k: loaded.optimizer[k] for k in ("sigma", "learning_rate", "update", "shaping",
                                                                "population_size")})
    again = optimizers.run_fused(es, donut, loaded.iterations, seeds=[3], population_every=5)[0]
    np.testing.assert_array_equal(again.mean, loaded.mean)
    np.testing.assert_array_equal(again.final_mean, loaded.final_mean)
