"""A solution found elsewhere (an evosax or EvoTorch run, a policy trained by another library) as
a one-point run record, so that robustness studies, reports and viewers take it like a run.

The record has one iteration: its mean, and its final mean, are the point; its fitness is
measured once on the landscape (with the evaluation key of seed 0 of the drivers, so a
stochastic landscape gives what an ask/tell run's first evaluation of that point would); it has
no search distribution (sigma 0) and no population (the expected fitness is NaN).
``run["runner"]`` is ``"point"`` and ``run["source"]`` says where the point came from.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers.base import OptimizerError
from sigmascope.optimizers.records import SUFFIX, RunRecord
from sigmascope.util.files import RefusedFile, npy_member, read_npy


def point_record(landscape: Landscape, theta, source: str = "a parameter vector", label: str = "point") -> RunRecord:
    """The one-point run record of ``theta`` (n,) on ``landscape``."""
    import jax

    from sigmascope.optimizers.run_setup import run_keys, run_record

    theta = np.asarray(theta, dtype=float)
    if theta.shape != (landscape.dimension,):
        raise OptimizerError(f"{landscape.name!r} takes {landscape.dimension} parameters; the point has shape "
                             f"{theta.shape}")
    state = landscape.state()  # before the evaluation: what it is measured with
    fitness = float(np.asarray(landscape.fitness(theta[None], jax.random.fold_in(run_keys(0)[1], 0)))[0])
    arrays = {"mean": theta[None], "fitness": np.array([fitness]), "expected_fitness": np.array([np.nan]),
              "sigma": np.zeros(1), "evaluations": np.ones(1, dtype=np.int32), "wall_time": np.zeros(1),
              "nonfinite": np.array([int(not np.isfinite(fitness))], dtype=np.int32), "final_mean": theta}
    return run_record(landscape, {"name": label, "sigma": None, "population_size": 1, "iterations": 1}, 0, arrays,
                      fitness, float("nan"), runner="point", wall_time=None, source=source, label=label,
                      landscape_state=state)


THETA_CAP = 2**28  # bytes of a point whose landscape is not known yet: 32 million float64 parameters


def load_point(path: str | Path, dimension: int | None = None) -> tuple[np.ndarray, RunRecord | None]:
    """A parameter vector from a file: a ``.npy`` vector, an ``.npz`` holding one array (or one
    named ``theta`` or ``final_mean``), or a run record (its final mean, and the record itself).
    The file may come from someone else: its array is checked before its data is read, against
    ``dimension`` (the landscape's, when the caller knows it) or else ``THETA_CAP`` bytes."""
    path = Path(path)
    try:
        if path.name.endswith(SUFFIX):
            record = RunRecord.load(path)
            return np.asarray(record.final_mean, dtype=float), record
        shape = None if dimension is None else (int(dimension),)
        if path.suffix == ".npz":
            return _from_npz(path, shape), None
        size = path.stat().st_size
        with path.open("rb") as handle:
            return _vector(read_npy(handle, size, what="the .npy", kinds="biuf", cap=THETA_CAP, shape=shape),
                           path), None
    except RefusedFile as error:
        raise OptimizerError(f"--theta {path}: {error}") from None
    except zipfile.BadZipFile as error:
        raise OptimizerError(f"--theta {path} is not a readable .npz (corrupt or truncated: {error})") from None
    except IsADirectoryError:
        raise OptimizerError(f"--theta {path} is a folder, not a parameter vector") from None
    except OSError as error:
        if isinstance(error, FileNotFoundError):
            raise
        raise OptimizerError(f"cannot read a parameter vector from {path}: {error.strerror or error}") from None


def _from_npz(path: Path, shape) -> np.ndarray:
    with zipfile.ZipFile(path) as archive:
        infos = {info.filename.removesuffix(".npy"): info for info in archive.infolist()}
        chosen = next((infos[name] for name in ("theta", "final_mean") if name in infos), None)
        if chosen is None and len(infos) == 1:
            chosen = next(iter(infos.values()))
        if chosen is None:
            raise OptimizerError(f"--theta {path} holds {', '.join(sorted(infos)) or 'nothing'}: name the vector "
                                 "theta (or keep one array)")
        return _vector(npy_member(archive, chosen, room=path.stat().st_size, cap=THETA_CAP, shape=shape), path)


def _vector(values, path: Path) -> np.ndarray:
    values = np.asarray(values)
    if values.ndim != 1 or not np.issubdtype(values.dtype, np.number):
        raise OptimizerError(f"--theta {path} must hold one vector of numbers, got {values.dtype} of shape "
                             f"{values.shape}")
    return values.astype(float)
