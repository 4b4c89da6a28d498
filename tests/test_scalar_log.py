"""``--log DIR``: per-iteration scalars as CSV and TensorBoard event files, equal to the records."""

import csv
import struct
import sys
import types
from collections import defaultdict

import numpy as np
import pytest

from sigmascope import cli, orchestration, recipes, scalar_log
from sigmascope.commands import reproduce, run_progress
from sigmascope.optimizers import RunRecord, find_records
from sigmascope.optimizers.loop import Iteration
from sigmascope.scalar_log import COLUMNS, RECORD_ARRAYS, TAGS

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def read_csv(path) -> dict[str, np.ndarray]:
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    assert tuple(rows[0]) == tuple(COLUMNS)
    columns = list(zip(*rows[1:]))
    return {name: np.array([float(v) for v in column]) for name, column in zip(COLUMNS, columns)}


def read_events(folder) -> dict[str, list[tuple[int, float]]]:
    """tag -> [(step, value)], with TensorBoard's own reader when it is installed, else by
    parsing the TFRecord file (each record's CRC checked) into tensorboardX's Event protobuf."""
    try:
        from tensorboard.backend.event_processing import event_accumulator
    except ImportError:
        event_accumulator = None
    if event_accumulator is not None:
        accumulator = event_accumulator.EventAccumulator(str(folder))
        accumulator.Reload()
        return {tag: [(e.step, e.value) for e in accumulator.Scalars(tag)] for tag in accumulator.Tags()["scalars"]}
    from tensorboardX.proto.event_pb2 import Event
    from tensorboardX.record_writer import masked_crc32c

    scalars = defaultdict(list)
    (path,) = folder.glob("events.out.tfevents.*")  # one file per run, earlier ones removed
    data, at = path.read_bytes(), 0
    while at < len(data):
        header = data[at:at + 8]
        (length,) = struct.unpack("<Q", header)
        assert struct.unpack("<I", data[at + 8:at + 12])[0] == masked_crc32c(header)
        body = data[at + 12:at + 12 + length]
        assert struct.unpack("<I", data[at + 12 + length:at + 16 + length])[0] == masked_crc32c(body)
        at += 16 + length
        event = Event.FromString(body)
        for value in event.summary.value:
            scalars[value.tag].append((event.step, value.simple_value))
    return dict(scalars)


def check_logged(log, record: RunRecord, name: str | None = None, tensorboard: bool = True) -> None:
    """The run's CSV rows and TensorBoard scalars are the record's arrays, once per iteration."""
    name = name or orchestration.record_name(record)
    rows = read_csv(log / f"{name}.csv")
    np.testing.assert_array_equal(rows["iteration"], np.arange(record.iterations))
    for column, array in RECORD_ARRAYS.items():
        np.testing.assert_array_equal(rows[column], record.arrays[array].astype(float), err_msg=column)
    if not tensorboard:
        assert not (log / name).exists()
        return
    events = read_events(log / name)
    assert set(events) == set(TAGS.values())
    for column, array in RECORD_ARRAYS.items():
        steps, values = zip(*events[TAGS[column]])
        assert list(steps) == list(range(record.iterations))  # no step twice
        np.testing.assert_array_equal(values, record.arrays[array].astype(np.float32), err_msg=column)


def records(out) -> list[RunRecord]:
    return [RunRecord.load(path) for path in find_records([out])]


def streamed_only(monkeypatch) -> None:
    """Fail if an ask/tell run's files were rewritten from its record (what the stream wrote must be right)."""
    def rewrite(*arguments):
        raise AssertionError("the streamed files did not hold the record's iterations")

    monkeypatch.setattr(scalar_log, "write_record", rewrite)


def test_a_fused_run_logs_each_records_rows(tmp_path, capsys):
    out, log = tmp_path / "out", tmp_path / "log"
    assert cli.main(["run", "--landscape", "donut", "--optimizer", "es", "--iterations", "6", "--seeds", "0-1",
                     "--out", str(out), "--log", str(log)]) == 0
    assert f"scalars of 2 run(s) in {log} (CSV and TensorBoard)" in capsys.readouterr().out
    found = records(out)
    assert len(found) == 2 and found[0].run["runner"] != "ask-tell"
    for record in found:
        check_logged(log, record)


def test_an_ask_tell_run_streams_its_rows_as_it_goes(tmp_path, monkeypatch, capsys):
    out, log = tmp_path / "out", tmp_path / "log"
    seen = []

    def seed(self, seed):
        def progress(done, total):  # after iteration done - 1 was logged
            (path,) = log.glob("*.csv")
            seen.append((done, path.name, len(path.read_text().splitlines()) - 1))
        return progress

    monkeypatch.setattr(run_progress.Reporter, "seed", seed)
    streamed_only(monkeypatch)
    assert cli.main(["run", "--landscape", "donut", "--optimizer", "cma", "--iterations", "6",
                     "--out", str(out), "--log", str(log)]) == 0
    (record,) = records(out)
    assert record.run["runner"] == "ask-tell"
    check_logged(log, record)
    name = orchestration.record_name(record)
    assert seen == [(done, f"{name}.csv", done) for done in range(1, 7)]  # each row on disk at once
    assert "best so far" not in capsys.readouterr().out  # no live table where stdout is no terminal


class Killed(BaseException):
    """The process killed mid-run: no handler runs, no checkpoint is written on the way out."""


@pytest.mark.parametrize("stop", [KeyboardInterrupt, Killed])
def test_a_resumed_ask_tell_run_logs_each_iteration_once(tmp_path, monkeypatch, stop):
    out, log = tmp_path / "out", tmp_path / "log"
    original = run_progress.Reporter.seed

    def stopping(self, seed):
        def progress(done, total):
            if done == 5:  # Ctrl-C checkpoints 5 iterations; a kill leaves the checkpoint of 4
                raise stop
        return progress

    monkeypatch.setattr(run_progress.Reporter, "seed", stopping)
    streamed_only(monkeypatch)
    arguments = ["run", "--landscape", "donut", "--optimizer", "cma", "--iterations", "9", "--checkpoint-every", "2",
                 "--out", str(out)]
    if stop is KeyboardInterrupt:
        assert cli.main([*arguments, "--log", str(log)]) == 130
    else:
        with pytest.raises(Killed):
            cli.main([*arguments, "--log", str(log)])
    (partial,) = log.glob("*.csv")
    assert len(read_csv(partial)["iteration"]) == 5  # iterations 0 .. 4, ahead of a kill's checkpoint
    monkeypatch.setattr(run_progress.Reporter, "seed", original)
    assert cli.main(["run", "--resume", str(out), "--log", str(log)]) == 0
    (record,) = records(out)
    assert record.run["resumed_at"] == (5 if stop is KeyboardInterrupt else 4)
    check_logged(log, record)
    assert list(log.glob("*.csv")) == [partial]


def test_without_tensorboardx_the_csv_is_written_and_a_note_printed_once(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)  # import tensorboardX fails
    out, log = tmp_path / "out", tmp_path / "log"
    assert cli.main(["run", "--landscape", "donut", "--optimizer", "es", "--iterations", "4", "--seeds", "0-1",
                     "--out", str(out), "--log", str(log)]) == 0
    printed = capsys.readouterr().out
    assert printed.count("pip install 'sigmascope[tensorboard]'") == 1
    assert f"scalars of 2 run(s) in {log} (CSV)" in printed
    for record in records(out):
        check_logged(log, record, tensorboard=False)


def test_an_unwritable_log_folder_is_a_usage_error_before_any_run(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    code = cli.main(["run", "--landscape", "donut", "--optimizer", "es", "--iterations", "4",
                     "--out", str(tmp_path / "out"), "--log", str(tmp_path / "file")])
    assert code == 2 and "cannot write to --log" in capsys.readouterr().err
    assert not list((tmp_path / "out").glob("*.run.npz"))


def fake_recipe():
    """A recipe of two fused ES runs per seed on the donut, the second a copy of the first (so
    their records share a name); it writes records only (no pictures)."""
    from sigmascope import landscapes
    from sigmascope.optimizers import OpenES, run_fused

    def run_all(seeds, iterations, progress=None):
        donut = landscapes.get("donut")
        chosen = [s for s in seeds for _ in range(2)]
        found = run_fused(OpenES(population_size=10), [donut] * len(chosen), iterations, seeds=chosen)
        return [(None, record) for record in found]

    def write(results, out, progress=None):
        return {"records": [r.save(out / f"run{i}") for i, (_, r) in enumerate(results)], "pictures": []}

    return types.SimpleNamespace(TITLE="fake", ITERATIONS=5, DEFAULT_SEEDS=(0,), REPORT={},
                                 configurations=lambda: [None, None], work_units=lambda seeds: 2 * len(seeds),
                                 run_all=run_all, write=write, summarize=lambda results: {})


def test_reproduce_logs_each_recipe_run_from_its_record(tmp_path, monkeypatch, capsys):
    """Through a small fake recipe: lehman2018 at 5 iterations takes some 15 s with its report."""
    monkeypatch.setitem(recipes.RECIPES, "fake", recipes.Recipe("fake", "fake"))
    monkeypatch.setattr(recipes.Recipe, "load", lambda self: fake_recipe())
    monkeypatch.setattr(reproduce, "_report", lambda *arguments: None)
    out, log = tmp_path / "out", tmp_path / "log"
    assert cli.main(["reproduce", "fake", "--out", str(out), "--log", str(log), "--seeds", "0,1",
                     "--iterations", "4"]) == 0
    assert "(4 runs, CSV and TensorBoard)" in " ".join(capsys.readouterr().out.split())  # rich wraps lines
    found = [RunRecord.load(out / f"run{i}.run.npz") for i in range(4)]
    for index, record in enumerate(found):
        name = orchestration.record_name(record) + ("-2" if index % 2 else "")
        check_logged(log, record, name)
    assert len(list(log.glob("*.csv"))) == 4


def test_the_live_table_shows_each_seeds_latest_iteration():
    from rich.console import Console

    table = run_progress.LiveTable()
    watch = table.watch(3)
    for t, (at_mean, population) in enumerate([(0.5, [0.1, 0.9]), (0.25, [np.nan, 0.2])]):
        watch(Iteration(t, np.zeros(2), 0.125, np.zeros((2, 2)), np.array(population), at_mean, 0.4,
                        evaluations=2 * (t + 1), wall_time=0.5 * (t + 1)))
    console = Console(record=True, width=160, force_terminal=False)
    console.print(table)
    row = console.export_text().splitlines()[-1].split()
    assert row == ["3", "1", "0.9", "0.25", "0.4", "0.125", "4"]  # best so far 0.9; 4 evaluations in 1 s
