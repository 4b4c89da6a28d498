"""Per-iteration scalars of runs, where researchers look: CSV files, and TensorBoard event files.

``sigmascope run --log DIR`` and ``sigmascope reproduce --log DIR`` write, for each run named
NAME (``orchestration.record_name``):

- ``DIR/NAME.csv``: a header line, then one row per iteration t = 0 .. T-1 with the columns of
  ``COLUMNS``: the run record's per-iteration arrays, floats as Python writes them (``repr``: they
  read back bit for bit; ``nan`` for a fitness that was not finite). Always written.
- ``DIR/NAME/events.out.tfevents.*``: the same scalars for TensorBoard (``tensorboard --logdir
  DIR``), one event per iteration with step = t and the tags of ``TAGS``, when tensorboardX (the
  ``tensorboard`` extra) is installed. TensorBoard keeps float32. The events' wall times are the
  record's ``wall_time`` after the moment the first row was written, so TensorBoard's "relative"
  axis is the run's own clock.

Without tensorboardX only the CSV files are written, and ``ScalarLog`` says once how to get the
rest: not an error.

Ask/tell runs stream: a ``RunLog`` is the runner's ``watch``, and writes each iteration as it
completes, so a long run can be watched live (the CSV is line-buffered, the events are flushed
every ``FLUSH_SECONDS``: a crash leaves complete rows). A run's files are always written whole,
never appended to: a resumed run rewrites them when its first iteration t arrives, rows 0 .. t-1
from the checkpoint it resumed from (which holds exactly what its record will), then streams
on. No iteration is logged twice, and the rows equal the record's, wall times included. Fused
runs and recipes, whose records come back at the end, write theirs with ``write_record``.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sigmascope.util.files import read_npz

# CSV column -> unit (the order of a row).
COLUMNS: dict[str, str] = {
    "iteration": "t, counted from 0",
    "fitness_at_mean": "fitness at the search distribution's mean (the landscape's units; maximized)",
    "expected_fitness": "mean fitness of the population sampled at t (the landscape's units)",
    "sigma": "the search distribution's spread at t (parameter units; 0 for none)",
    "evaluations": "cumulative candidate evaluations after t (a count)",
    "wall_time": "cumulative wall-clock seconds after t since the run started",
}
# CSV column -> TensorBoard tag.
TAGS = {"fitness_at_mean": "fitness/at_mean", "expected_fitness": "fitness/expected", "sigma": "sigma",
        "evaluations": "evaluations", "wall_time": "wall_time"}
# CSV column -> the run record's per-iteration array (and the checkpoint's history.<name>).
RECORD_ARRAYS = {"fitness_at_mean": "fitness", "expected_fitness": "expected_fitness", "sigma": "sigma",
                 "evaluations": "evaluations", "wall_time": "wall_time"}
FLUSH_SECONDS = 2  # how often streamed TensorBoard events reach the disk at the latest
NOTE = ("note: {folder} gets CSV files only; TensorBoard event files need the tensorboard extra "
        "(tensorboardX not installed): pip install 'sigmascope[tensorboard]'")


def tensorboard_available() -> bool:
    """Whether tensorboardX imports here (a failing import is the same as none)."""
    try:
        import tensorboardX  # noqa: F401
    except ImportError:
        return False
    return True


class ScalarLog:
    """One log folder (``--log DIR``): created and checked writable at once, before any run."""

    def __init__(self, folder: str | Path, say: Callable[[str], None] = print):
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise NotADirectoryError(f"{self.folder} exists and is not a folder")
        self.folder.mkdir(parents=True, exist_ok=True)
        probe = self.folder / ".sigmascope-write-test"
        probe.write_bytes(b"")
        probe.unlink()
        self.tensorboard = tensorboard_available()
        if not self.tensorboard:
            say(NOTE.format(folder=self.folder))

    @property
    def formats(self) -> str:
        """What the folder gets, for people: "CSV and TensorBoard" or "CSV"."""
        return "CSV and TensorBoard" if self.tensorboard else "CSV"

    def run(self, name: str, checkpoint: str | Path | None = None) -> RunLog:
        """The files of the run ``name``; ``checkpoint`` is where a resumed run's rows come from."""
        return RunLog(self, name, checkpoint)


class RunLog:
    """One run's CSV file and TensorBoard folder, a row at a time. Callable: the ask/tell runner's
    ``watch`` (``optimizers.loop.Iteration``). Close it when the run ends, however it ends."""

    def __init__(self, log: ScalarLog, name: str, checkpoint: str | Path | None = None):
        self.log, self.name = log, name
        self.checkpoint = Path(checkpoint) if checkpoint is not None else None
        self.csv_path, self.events_folder = log.folder / f"{name}.csv", log.folder / name
        self.rows = 0  # iterations 0 .. rows-1 are in the files
        self.complete = True  # False when rows before a resumed run's first iteration could not be read
        self._file = self._csv = self._events = self._origin = None

    def __call__(self, iteration) -> None:
        if self._file is None:  # the run's first iteration here: the files begin anew
            self.open()
            if iteration.t > 0:
                self._rows_from_checkpoint(iteration.t)
        self.add(iteration.t, iteration.fitness_at_mean, iteration.expected_fitness, iteration.sigma,
                 iteration.evaluations, iteration.wall_time)

    def open(self) -> None:
        """Start the run's files afresh: the CSV with its header, an event file in place of any
        earlier ones (whose rows a resumed run writes again)."""
        self.close()
        self._file = open(self.csv_path, "w", buffering=1, newline="", encoding="utf-8")  # line-buffered
        self._csv = csv.writer(self._file, lineterminator="\n")
        self._csv.writerow(COLUMNS)
        if self.log.tensorboard:
            self._events = _event_writer(self.events_folder)
        self.rows, self.complete, self._origin = 0, True, None

    def add(self, t: int, fitness_at_mean, expected_fitness, sigma, evaluations, wall_time) -> None:
        """Iteration t's row (after rows 0 .. t-1), in the units of ``COLUMNS``."""
        if self._file is None:
            self.open()
        if t != self.rows:
            raise ValueError(f"scalar log {self.name}: iteration {t} after {self.rows} rows")
        values = (float(fitness_at_mean), float(expected_fitness), float(sigma), int(evaluations), float(wall_time))
        self._csv.writerow((int(t), *values))
        if self._events is not None:
            self._event(t, values)
        self.rows = t + 1

    def add_rows(self, arrays: dict[str, np.ndarray], count: int | None = None) -> None:
        """Rows 0 .. count-1 (default all) from per-iteration arrays named as in a run record."""
        columns = [np.asarray(arrays[name]) for name in RECORD_ARRAYS.values()]
        for t in range(len(columns[0]) if count is None else count):
            self.add(t, *(column[t] for column in columns))

    def holds(self, record) -> bool:
        """Whether the files hold exactly the record's iterations (else rewrite them from it)."""
        return self.complete and self.rows == record.iterations

    def close(self) -> None:
        """Flush and close the files (a second close does nothing)."""
        if self._events is not None:
            self._events.close()
        if self._file is not None:
            self._file.close()
        self._file = self._csv = self._events = None

    def _event(self, t: int, values: tuple) -> None:
        from tensorboardX.proto.summary_pb2 import Summary

        if self._origin is None:
            self._origin = time.time() - values[-1]
        summary = Summary(value=[Summary.Value(tag=tag, simple_value=value)
                                 for tag, value in zip(TAGS.values(), values)])
        self._events.add_summary(summary, global_step=int(t), walltime=self._origin + values[-1])

    def _rows_from_checkpoint(self, count: int) -> None:
        """Rows 0 .. count-1 of a resumed run, from the checkpoint it resumed from (read before
        the run writes its next one). If they cannot be read, the gap stays and ``complete`` is
        False: whoever holds the finished record then rewrites the files from it."""
        try:
            wanted = [f"history.{name}" for name in RECORD_ARRAYS.values()]
            data = read_npz(self.checkpoint, stored=True, names=wanted)  # bounded: a checkpoint is a file
            arrays = {name: data[f"history.{name}"] for name in RECORD_ARRAYS.values()}
            self.add_rows(arrays, count)
        except (OSError, TypeError, KeyError, ValueError, IndexError):  # RefusedFile is a ValueError
            self.open()
            self.rows, self.complete = count, False


def write_record(log: ScalarLog, record, name: str) -> RunLog:
    """A finished record's rows, as the run ``name``'s files written whole."""
    run = log.run(name)
    try:
        run.open()
        run.add_rows(record.arrays)
    finally:
        run.close()
    return run


def finish(stream: RunLog | None, record, name: str) -> None:
    """After a streamed run ended with ``record``: close its files, and write them anew from the
    record, as ``name``, unless they hold exactly its iterations under that name already."""
    if stream is None:
        return
    stream.close()
    if not (stream.holds(record) and stream.name == name):
        write_record(stream.log, record, name)


def _event_writer(folder: Path):
    """A tensorboardX writer of a new event file in ``folder``, earlier event files removed. Its
    first event is a session start at step 0, so that a TensorBoard that had read the removed
    files forgets their steps."""
    from tensorboardX import FileWriter
    from tensorboardX.proto.event_pb2 import Event, SessionLog

    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("events.out.tfevents.*"):
        old.unlink()
    writer = FileWriter(str(folder), max_queue=100, flush_secs=FLUSH_SECONDS)
    writer.add_event(Event(session_log=SessionLog(status=SessionLog.START)), step=0)
    return writer
