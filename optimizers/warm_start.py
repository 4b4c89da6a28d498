"""Warm starts: runs that begin from a policy trained elsewhere (``sigmascope run --theta FILE``,
``start=FILE`` or ``start=WarmStart(...)`` in ``optimizers.run``, ``run_fused`` and ``train``).

Every seed starts from the same theta: an evolution strategy's first mean (CMA-ES's mean, the
GA's first generation mutated from copies of it), TRPO's and PPO's policy mean network. The
noise around it is each seed's own. A warm-started record says so: ``run["warm_start"]`` names
the file (``source``, its name without its folder) and its ``sha256``, and the array ``start``
(n,) holds theta as float64 (docs/run-records.md).

The file is someone else's: it is read by ``point.load_point`` (the reader ``robustness --theta``
uses), its array checked against the landscape's dimension before its data is read, then
refused unless every value is finite. A start given as an array (what the recipes pass: their
papers' own initializations) is no warm start: it leaves the record as it always was.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from pathlib import Path

import numpy as np

from sigmascope.optimizers.base import OptimizerError

SHA256_HEX = 64  # characters of a sha256 digest in hex


@dataclasses.dataclass(frozen=True, eq=False)
class WarmStart:
    """The start of a warm-started run: ``theta`` (n,) in the landscape's parameter units, the
    name of the file it came from and that file's sha256 (hex)."""

    theta: np.ndarray
    source: str
    sha256: str

    def __post_init__(self) -> None:
        theta = np.array(self.theta, dtype=np.float64)
        if theta.ndim != 1 or theta.size < 1:
            raise OptimizerError(f"a warm start is one vector of parameters, got shape {theta.shape}")
        if not np.isfinite(theta).all():
            bad = int(np.flatnonzero(~np.isfinite(theta))[0])
            raise OptimizerError(f"{self.source}: a start must be finite; parameter {bad} is {theta[bad]}")
        if not isinstance(self.sha256, str) or len(self.sha256) != SHA256_HEX:
            raise OptimizerError(f"a warm start's sha256 is {SHA256_HEX} hex digits, got {self.sha256!r}")
        theta.setflags(write=False)
        object.__setattr__(self, "theta", theta)

    def described(self) -> dict:
        """What the record's run section says of it."""
        return {"warm_start": {"source": self.source, "sha256": self.sha256}}

    def arrays(self) -> dict:
        """What the record's arrays hold of it."""
        return {"start": np.array(self.theta)}


def load(path: str | os.PathLike, dimension: int) -> WarmStart:
    """The warm start in ``path`` (a ``.npy`` vector, an ``.npz`` holding ``theta``, or a run
    record's final mean) for a landscape of ``dimension`` parameters; ``OptimizerError`` in one
    line naming the file otherwise (missing, unreadable, of another size, not finite)."""
    from sigmascope.optimizers.point import load_point

    path = Path(path)
    if not path.is_file():
        raise OptimizerError(f"--theta {path} {'is not a file' if path.exists() else 'does not exist'}")
    theta, _ = load_point(path, dimension)
    if theta.shape != (dimension,):  # a run record's final mean: checked once it is read
        raise OptimizerError(f"--theta {path} holds {theta.size} parameters; the landscape takes {dimension}")
    if not np.isfinite(theta).all():
        bad = int(np.flatnonzero(~np.isfinite(theta))[0])
        raise OptimizerError(f"--theta {path}: a start must be finite; parameter {bad} is {theta[bad]}")
    digest = hashlib.sha256()
    with path.open("rb") as handle:  # read in bounded pieces: load_point has bounded the file
        for piece in iter(lambda: handle.read(2**20), b""):
            digest.update(piece)
    return WarmStart(theta, path.name, digest.hexdigest())


def resolved(start, dimension: int):
    """``start`` as the drivers take it: (the start point for ``run_setup.start_point``, the
    ``WarmStart`` the record describes or None). A file (str or path) is loaded; a ``WarmStart``
    is checked against ``dimension``; anything else (None, an array) is passed on, no warm start."""
    if isinstance(start, (str, os.PathLike)):
        start = load(start, dimension)
    if not isinstance(start, WarmStart):
        return start, None
    if start.theta.shape != (dimension,):
        raise OptimizerError(f"{start.source} holds {start.theta.size} parameters; the landscape takes {dimension}")
    return start.theta, start


def record_arrays(warm: WarmStart | None) -> dict:
    """The arrays a record of a run from ``warm`` adds (none for a cold run)."""
    return {} if warm is None else warm.arrays()


def record_run(warm: WarmStart | None) -> dict:
    """What a record of a run from ``warm`` adds to its run section (nothing for a cold run)."""
    return {} if warm is None else warm.described()
