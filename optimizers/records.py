"""Run records: what every optimization leaves behind, and what reports, viewers, notebooks and
robustness studies read.

A record is one file, ``*.run.npz``: a zip archive (no pickle anywhere) holding

- ``record.json``: ``format`` ("sigmascope-run-record"), ``version``, the landscape config,
  the optimizer config (every hyperparameter, plus ``iterations`` and ``population_size``), the
  seed, how it was run, and a description of every array below (so the file explains itself);
- one ``.npy`` member per array (loaded with ``allow_pickle=False``).

Per iteration t = 0 .. T-1 (the state *before* that iteration's update):
``mean`` (T, n), ``fitness`` at the mean (T,), ``expected_fitness`` = the population's mean
fitness (T,) -- the quantity ES maximizes --, ``sigma`` (T,), ``evaluations`` cumulative
after the iteration (T,), ``wall_time`` seconds since the run started, cumulative (T,),
``nonfinite`` fitness values seen (T,). A stateful landscape (one that normalizes observations
with running statistics) leaves ``landscape_state`` in record.json: the state ``final_fitness``
was measured with, which studies of the final mean restore. Then ``final_mean`` (n,) after all T
updates, ``final_fitness`` at it and ``final_expected_fitness`` of a population sampled around
it. Optionally ``population`` (K, P, n) and ``population_fitness`` (K, P) at iterations
``population_iterations`` (K,); and for large n, ``mean`` may keep only the iterations
``mean_iterations`` (J,) instead of every one.

Counting: ``evaluations`` counts the candidates the optimizer asked for; the diagnostic
evaluation of the fitness at the mean is not counted (ES itself never needs it).

Records are written atomically (a temporary file in the same folder, fsync, rename): a crash
leaves either the old file or the new one, never half of one. Loading a file that is not a
record, is truncated, or has a version this code does not know raises ``RecordError`` with
one clear message. Members are stored uncompressed, and a loader checks every member's size and
``.npy`` header against the shapes record.json declares (and those shapes against each other)
before it reads a byte of data: a damaged or hostile file is refused at once, never after
allocating what it claims to hold.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sigmascope.optimizers import record_schema
from sigmascope.util.files import (
    ARRAY_CAP,
    JSON_CAP,
    RefusedFile,
    check_json_size,
    npy_member,
    parse_json,
    shared_mode,
    write_atomically,
)

FORMAT = "sigmascope-run-record"
VERSION = 1
SUFFIX = ".run.npz"

ARRAY_DESCRIPTIONS = {
    "mean": "search distribution mean at iteration t, before its update (T, n)",
    "fitness": "fitness at the mean at iteration t (T,), maximized",
    "expected_fitness": "mean fitness of the population sampled at iteration t (T,)",
    "sigma": "search distribution spread at iteration t, parameter units; 0 for none (T,)",
    "evaluations": "cumulative candidate evaluations after iteration t (T,)",
    "wall_time": "cumulative wall-clock seconds after iteration t (T,)",
    "nonfinite": "non-finite fitness values in the population of iteration t (T,)",
    "final_mean": "mean after the last update (n,)",
    "population": "candidates at iterations population_iterations (K, P, n)",
    "population_fitness": "fitness of those candidates (K, P)",
    "population_iterations": "iterations at which the population was kept (K,)",
    "mean_iterations": "iterations whose means ``mean`` holds when not every one was kept (J,)",
    "start": "the warm start the run began from, float64 (n,): run.warm_start names its file",
}
PER_ITERATION = ("mean", "fitness", "expected_fitness", "sigma", "evaluations", "wall_time", "nonfinite")
OPTIONAL = ("population", "population_fitness", "population_iterations")


class RecordError(ValueError):
    """A file that is not a readable run record of a known version, or data that cannot be one."""


@dataclass(repr=False)
class RunRecord:
    landscape: dict[str, Any]
    optimizer: dict[str, Any]
    seed: int
    arrays: dict[str, np.ndarray]
    final_fitness: float  # at final_mean
    final_expected_fitness: float  # mean fitness of a population sampled around final_mean
    run: dict[str, Any] = field(default_factory=dict)  # runner, wall-time kind, versions ...
    # What a stateful landscape had learned by the end (e.g. observation statistics), with which
    # final_fitness was measured; None for the stateless ones. ``landscapes.for_record`` restores it.
    landscape_state: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        self.arrays = {k: np.asarray(v) for k, v in self.arrays.items()}
        self.validate()

    def __repr__(self) -> str:  # the arrays can hold millions of numbers: name them, do not print them
        return (f"RunRecord(landscape={self.landscape.get('name')!r}, optimizer={self.optimizer.get('name')!r}, "
                f"seed={self.seed}, iterations={self.iterations}, final_fitness={self.final_fitness:.6g})")

    # -- access ------------------------------------------------------------------------------

    def __getattr__(self, name: str) -> np.ndarray:
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(name)

    @property
    def iterations(self) -> int:
        return int(self.arrays["fitness"].shape[0])

    @property
    def label(self) -> str:
        """A short human label for the configuration: the recipe's ("ES sigma 0.16"), else
        the optimizer and its knob ("openai-es sigma 0.16", "finite-difference momentum 0.9")."""
        if "label" in self.run:
            return str(self.run["label"])
        config = self.optimizer
        if config.get("sigma") is not None:
            return f"{config['name']} sigma {config['sigma']:g}"
        momentum = config.get("momentum") or 0
        return f"{config['name']}" + (f" momentum {momentum:g}" if momentum else "")

    @property
    def mean_trajectory(self) -> np.ndarray:
        """Start, every kept mean, and the final mean: (T + 1, n) when every mean was kept."""
        return np.concatenate([self.arrays["mean"], self.arrays["final_mean"][None]])

    @property
    def has_population(self) -> bool:
        return "population" in self.arrays

    def validate(self) -> None:
        """Raise ``RecordError`` unless the arrays fit together (bad data never gets written)."""
        check_shapes({k: v.shape for k, v in self.arrays.items()})
        steps = self.iterations
        for name in ("mean_iterations", "population_iterations"):
            at = self.arrays.get(name)
            if at is not None and at.size and (at.min() < 0 or at.max() >= steps):
                raise RecordError(f"{name} must index iterations of the run (0 .. {steps - 1})")
        if not isinstance(self.seed, int):
            raise RecordError(f"seed must be an int, got {self.seed!r}")
        if self.landscape_state is not None and not isinstance(self.landscape_state, dict):
            raise RecordError("landscape_state must be a JSON object or absent")
        problem = record_schema.warm_start_problem(self.run, self.arrays)
        if problem is None and "start" in self.arrays and not np.isfinite(self.arrays["start"]).all():
            problem = "the array start (a warm start) holds values that are not finite"
        if problem is not None:
            raise RecordError(problem)

    def summary(self) -> dict[str, Any]:
        """The JSON summary ``sigmascope inspect --json`` prints."""
        return {
            "format": FORMAT,
            "version": VERSION,
            "landscape": self.landscape["name"],
            "optimizer": self.optimizer["name"],
            "config": self.optimizer,
            "landscape_config": self.landscape,
            "seed": self.seed,
            "iterations": self.iterations,
            "final_mean": _jsonable(self.arrays["final_mean"]),
            "final_fitness": _jsonable(self.final_fitness),
            "final_expected_fitness": _jsonable(self.final_expected_fitness),
            "evaluations": int(self.arrays["evaluations"][-1]) if self.iterations else 0,
            "nonfinite": int(self.arrays["nonfinite"].sum()),
            "wall_time": _jsonable(self.arrays["wall_time"][-1]) if self.iterations else 0.0,
            "run": self.run,
            "mean_trajectory": _jsonable(self.mean_trajectory),
            "mean_iterations": _jsonable(self.arrays["mean_iterations"]) if "mean_iterations" in self.arrays else None,
            "history": {
                "evaluations": _jsonable(self.arrays["evaluations"]),
                "fitness": _jsonable(self.arrays["fitness"]),
                "expected_fitness": _jsonable(self.arrays["expected_fitness"]),
                "sigma": _jsonable(self.arrays["sigma"]),
            },
        }

    # -- files -------------------------------------------------------------------------------

    def save(self, path: str | os.PathLike) -> Path:
        """Write atomically to ``path`` (``.run.npz`` is appended if missing)."""
        self.validate()
        path = Path(path)
        if not path.name.endswith(SUFFIX):
            path = path.with_name(path.name + SUFFIX)
        path.parent.mkdir(parents=True, exist_ok=True)
        header = {
            "format": FORMAT,
            "version": VERSION,
            "landscape": self.landscape,
            "optimizer": self.optimizer,
            "seed": self.seed,
            "final_fitness": _jsonable(self.final_fitness),
            "final_expected_fitness": _jsonable(self.final_expected_fitness),
            "run": self.run,
            "landscape_state": self.landscape_state,
            "arrays": {
                k: {"shape": list(v.shape), "dtype": str(v.dtype), "description": ARRAY_DESCRIPTIONS[k]}
                for k, v in self.arrays.items()
            },
        }
        text = json.dumps(header, indent=1, allow_nan=True)
        _check_readable(text, path)

        def fill(handle) -> None:
            with zipfile.ZipFile(handle, "w", zipfile.ZIP_STORED) as archive:
                archive.writestr("record.json", text)
                for name, array in self.arrays.items():
                    buffer = io.BytesIO()
                    np.lib.format.write_array(buffer, np.ascontiguousarray(array), allow_pickle=False)
                    archive.writestr(f"{name}.npy", buffer.getvalue())

        write_atomically(path, fill, mode=shared_mode())  # records are shared, not private
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> RunRecord:
        path = Path(path)
        try:
            with zipfile.ZipFile(path) as archive:
                header = _read_header(archive, path)
                declared = _declared_arrays(header, path)
                try:
                    check_shapes({name: shape for name, (shape, _) in declared.items()})
                    problem = record_schema.array_problem(declared)
                    if problem is not None:
                        raise RecordError(problem)
                except RecordError as error:
                    raise RecordError(f"{path} declares arrays that do not fit together: {error}") from None
                room = path.stat().st_size  # what the members can hold at most, all together
                arrays = {}
                for name, (shape, dtype) in declared.items():
                    arrays[name] = _read_member(archive, path, name, shape, dtype, room)
                    room -= archive.getinfo(f"{name}.npy").compress_size
                return cls(
                    landscape=header["landscape"],
                    optimizer=header["optimizer"],
                    seed=header["seed"],
                    arrays=arrays,
                    final_fitness=_float(header["final_fitness"]),
                    final_expected_fitness=_float(header["final_expected_fitness"]),
                    run=header.get("run", {}),
                    landscape_state=header.get("landscape_state"),
                )
        except RecordError as error:
            if str(error).startswith(str(path)):
                raise
            raise RecordError(f"{path} is not a valid run record: {error}") from None  # its own checks
        except FileNotFoundError:
            raise RecordError(f"{path}: no such file") from None
        except IsADirectoryError:
            raise RecordError(f"{path} is a folder, not a run record") from None
        except (zipfile.BadZipFile, KeyError, ValueError, TypeError, EOFError, OSError) as error:
            raise RecordError(f"{path} is not a readable run record (corrupt or truncated: {error})") from None


def check_shapes(shapes: dict[str, tuple[int, ...]]) -> None:
    """Raise ``RecordError`` unless arrays of these shapes make a record: every per-iteration
    array has one entry per iteration, the means and populations share one dimension. Used on
    the arrays of a record, and on the shapes a file declares, before its data is read."""
    missing = [k for k in PER_ITERATION + ("final_mean",) if k not in shapes]
    if missing:
        raise RecordError(f"run record lacks arrays: {', '.join(missing)}")
    mean = shapes["mean"]
    if len(mean) != 2:
        raise RecordError(f"mean must be (T, n), got shape {mean}")
    if len(shapes["fitness"]) != 1:
        raise RecordError(f"fitness must be (T,), got shape {shapes['fitness']}")
    steps, dimension = shapes["fitness"][0], mean[1]
    for k in PER_ITERATION[1:]:
        if shapes[k] != (steps,):
            raise RecordError(f"{k} must have shape ({steps},), got {shapes[k]}")
    if "mean_iterations" in shapes:
        if shapes["mean_iterations"] != (mean[0],):
            raise RecordError("mean_iterations must give one iteration of the run per kept mean")
    elif mean[0] != steps:
        raise RecordError(f"mean must have one row per iteration ({steps}), got {mean[0]}")
    if shapes["final_mean"] != (dimension,) or shapes.get("start", (dimension,)) != (dimension,):
        raise RecordError("final_mean and start must have the mean's dimension")
    present = [k for k in OPTIONAL if k in shapes]
    if present and len(present) != len(OPTIONAL):
        raise RecordError("population, population_fitness and population_iterations go together")
    if present:
        pop, pop_fit, at = (shapes[k] for k in OPTIONAL)
        if len(pop) != 3 or pop[2] != dimension or pop_fit != pop[:2]:
            raise RecordError("population must be (K, P, n) with fitness (K, P)")
        if at != (pop[0],):
            raise RecordError("population_iterations must give one iteration per kept population")


def _read_header(archive: zipfile.ZipFile, path: Path) -> dict:
    """record.json, bounded before it is read (stored uncompressed, as records are written, and at
    most ``JSON_CAP`` bytes; ``files.parse_json``), then checked against the schema
    (``record_schema``): every field anything reads has its type before anything reads it."""
    info = archive.getinfo("record.json")
    if info.compress_type != zipfile.ZIP_STORED or info.compress_size != info.file_size:
        raise RecordError(f"{path}: record.json is compressed; records store it uncompressed")
    if info.file_size > min(JSON_CAP, path.stat().st_size):
        raise RecordError(f"{path}: record.json is larger than any record's description (corrupt or hostile)")
    try:
        header = parse_json(archive.read(info), what="record.json")
    except RefusedFile as error:
        raise RecordError(f"{path}: {error}") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise RecordError(f"{path} is not a sigmascope run record")
    if header.get("version") != VERSION:
        raise RecordError(
            f"{path} is a run record of version {record_schema.shown(header.get('version'))}; this sigmascope "
            f"reads version {VERSION}"
        )
    problem = record_schema.validate(header)
    if problem is not None:
        raise RecordError(f"{path} is not a valid run record: {problem}")
    return header


def _check_readable(text: str, path: Path) -> None:
    """Refuse to write a record that ``load`` would refuse: the same bounds and the same schema."""
    try:
        check_json_size(text.encode("utf-8"), what="its record.json")
    except RefusedFile as error:
        raise RecordError(f"{path} would not load again, so it is not written: {error} (a start point of millions "
                          "of parameters: keep it in the arrays, not in the landscape's config)") from None
    problem = record_schema.validate(json.loads(text))
    if problem is not None:
        raise RecordError(f"{path} would not load again, so it is not written: {problem}")


def _declared_arrays(header: dict, path: Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """The arrays record.json describes: name -> (shape, dtype), each of a known name, with
    non-negative integer extents and a plain numeric dtype (never an object one)."""
    described = header["arrays"]
    if not isinstance(described, dict):
        raise RecordError(f"{path}: record.json's arrays must be an object")
    declared = {}
    for name, entry in described.items():
        if name not in ARRAY_DESCRIPTIONS:
            raise RecordError(f"{path}: unknown array {record_schema.shown(name)}")
        shape = entry.get("shape") if isinstance(entry, dict) else None
        if not isinstance(shape, list) or not all(type(s) is int and 0 <= s < 2**40 for s in shape) \
                or len(shape) > 3:
            raise RecordError(f"{path}: array {name!r} has no valid shape")
        if not isinstance(entry.get("dtype"), str) or entry["dtype"] not in record_schema.DTYPES:
            raise RecordError(f"{path}: array {name!r} has dtype {record_schema.shown(entry.get('dtype'))}; "
                              "records hold plain numbers only")
        declared[name] = (tuple(shape), np.dtype(entry["dtype"]))
    return declared


def _read_member(archive: zipfile.ZipFile, path: Path, name: str, shape, dtype, room: int) -> np.ndarray:
    """One array, read only once its member is known to hold exactly what record.json declares:
    stored uncompressed, no larger than the file can hold, and with a ``.npy`` header of the
    declared shape and dtype whose data fills the member to its end (``files.npy_member``)."""
    try:
        return npy_member(archive, archive.getinfo(f"{name}.npy"), room=room, stored=True, shape=shape, dtype=dtype,
                          cap=min(ARRAY_CAP, room))
    except RefusedFile as error:
        raise RecordError(f"{path}: array {name!r}: {error}") from None


def find_records(paths) -> list[Path]:
    """Expand files and folders into the run-record files they hold, sorted."""
    found: list[Path] = []
    for entry in map(Path, paths):
        if entry.is_dir():
            found.extend(sorted(entry.rglob(f"*{SUFFIX}")))
        else:
            found.append(entry)
    return found


def _float(value) -> float:
    """JSON null (how non-finite numbers are written) back to NaN."""
    return math.nan if value is None else float(value)


def _jsonable(value):
    array = np.asarray(value)
    if array.dtype.kind in "iub":
        return array.tolist()
    as_list = array.astype(float).tolist()
    return _nan_to_none(as_list)


def _nan_to_none(value):
    if isinstance(value, list):
        return [_nan_to_none(v) for v in value]
    return None if isinstance(value, float) and not math.isfinite(value) else value
