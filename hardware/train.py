"""Training on a rig, one real episode at a time, on the same ask/tell driver as every other run
(``optimizers.loop.run``): interruption (Ctrl-C, a lost cable, a crash, a kill) loses nothing,
and the run ends in an ordinary run record (``run.run.npz``); ``inspect`` reads it, and its
policy is studied in the simulator with ``--theta`` (docs/hardware.md).

Two files make it resumable. The driver's checkpoint (``checkpoint.npz``) holds the optimizer's
state after every completed iteration. The evaluator here (``EpisodeBackend``) keeps every
episode's fitness by iteration, with a digest of the batch it belongs to (``evaluated.json``,
replaced atomically after every episode). On resume the driver asks for the same batch again
(``ask`` is a pure function of the state), so only the episodes not yet run are run, also when
the kill came after the last iteration's checkpoint. ``episodes.jsonl`` gets one line per
episode (iteration, index, cost) and is appended to; a kill between an episode and its line is
repaired from ``evaluated.json``.

Each iteration runs the mean first (its cost is the learning curve) and then the optimizer's
candidates. The driver's last step (t = T) measures the final mean; on a rig only the mean is
run (each candidate would cost a real episode), so ``final_expected_fitness`` is NaN.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sigmascope.landscapes.base import Landscape
from sigmascope.optimizers.backends import Backend, Evaluator
from sigmascope.util.files import JSON_CAP, RefusedFile, parse_json, write_text

CHECKPOINT = "checkpoint.npz"
EVALUATED = "evaluated.json"
LOG = "episodes.jsonl"
RECORD = "run.run.npz"


def train(landscape: Landscape, optimizer, iterations: int, out: Path, seed: int = 0, start=None,
          progress: Callable[[str], None] | None = None):
    """``iterations`` of ``optimizer`` on ``landscape`` (a rig's, one episode per evaluation) from
    ``start``, resuming from ``out``; the run record (also saved as ``out/run.run.npz``). A run
    already finished in ``out`` is returned as it is."""
    from sigmascope.optimizers import OptimizerError, RunRecord
    from sigmascope.optimizers.loop import run

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if (out / RECORD).exists():
        record = RunRecord.load(out / RECORD)
        if record.iterations != iterations or record.seed != seed or record.optimizer["name"] != optimizer.name:
            raise OptimizerError(f"{out} holds a finished run of another kind ({record.optimizer['name']}, "
                                 f"{record.iterations} iterations, seed {record.seed}): give another --out")
        return record
    _refuse_an_old_checkpoint(out / CHECKPOINT)
    record = run(optimizer, landscape, iterations, seed=seed, start=start,
                 backend=EpisodeBackend(out, iterations, progress), checkpoint=out / CHECKPOINT, checkpoint_every=1)
    record.save(out / RECORD)
    (out / CHECKPOINT).unlink(missing_ok=True)
    (out / EVALUATED).unlink(missing_ok=True)
    return record


def _refuse_an_old_checkpoint(path: Path) -> None:
    """sigmascope 0.2.0's trainer kept its own checkpoint (the state before an iteration and that
    iteration's episodes); this one is the driver's. Say so, rather than that it is unreadable."""
    from sigmascope.optimizers import OptimizerError

    if not path.exists():
        return
    try:
        with np.load(path, allow_pickle=False) as old:
            written_by_0_2 = "meta" not in old.files and "done" in old.files
    except (OSError, ValueError):
        return  # the driver says what is wrong with it
    if written_by_0_2:
        raise OptimizerError(f"{path} was written by sigmascope 0.2.0's rig trainer: finish that training with "
                             "0.2.0, or start this one in another --out")


def costs(record) -> list[float]:
    """The cost of the mean at every iteration, then of the final mean (J^2; fitness = -cost)."""
    return [-float(f) for f in record.fitness] + [-float(record.final_fitness)]


class EpisodeBackend(Backend):
    """Evaluation on the rig, episode by episode, each one saved before the next (an evaluation
    backend of ``optimizers.loop.run``)."""

    name = "rig-episodes"

    def __init__(self, out: Path, iterations: int, progress: Callable[[str], None] | None = None):
        self.out, self.iterations, self.progress = Path(out), iterations, progress

    def evaluator(self, landscape: Landscape, eval_key, optimizer):
        backend = self

        class _Episodes(Evaluator):
            def describe(self):
                return {"name": backend.name, "one_episode_per_evaluation": True}

            def __call__(self, state, candidates, t):
                return backend.evaluate(landscape, eval_key, state, candidates, t)

        self.first_call = True
        return _Episodes()

    def evaluate(self, landscape: Landscape, eval_key, state, candidates, t: int):
        """(fitness at the mean, fitness of the candidates) of iteration t, one episode each."""
        import jax

        batch = np.concatenate([np.asarray(state.mean)[None], np.asarray(candidates)])
        if t == self.iterations:  # the final mean only: candidates would be real episodes for one number
            batch = batch[:1]
        done = self._restored(t, batch)
        with open(self.out / LOG, "a", buffering=1) as log:
            self._repair(log, t, done)
            key = jax.random.fold_in(eval_key, t)
            for index in range(len(done), len(batch)):
                fitness = float(landscape.fitness(batch[index][None], key)[0])
                done.append(fitness)
                self._save(t, batch, done)
                log.write(json.dumps({"iteration": t, "episode": index, "cost": -fitness}) + "\n")
                if self.progress:
                    self.progress(f"iteration {t}, episode {index + 1}/{len(batch)}: cost {-fitness:.4g}")
        fitness = np.asarray(done[1:]) if t < self.iterations else np.full(len(candidates), np.nan)
        return done[0], fitness

    def _restored(self, t: int, batch) -> list[float]:
        """The episodes of iteration t already run (this very batch), announced on resume."""
        self.evaluated = _read_json(self.out / EVALUATED) if self.first_call else self.evaluated
        saved = self.evaluated.get(str(t))
        done = list(saved["done"]) if saved and saved["batch_sha256"] == _digest(batch) else []
        if self.first_call and (t > 0 or done) and self.progress:
            self.progress(f"resuming at iteration {t}, episode {len(done)} of it")
        self.first_call = False
        return done

    def _save(self, t: int, batch, done: list[float]) -> None:
        self.evaluated[str(t)] = {"batch_sha256": _digest(batch), "done": done}
        # JSON keeps floats exactly (repr round-trips); a crash leaves the old file or the new one
        write_text(self.out / EVALUATED, json.dumps(self.evaluated))

    def _repair(self, log, t: int, done: list[float]) -> None:
        """A kill between an episode and its log line: the in-progress file is the truth."""
        logged = sum(1 for row in _rows(self.out / LOG) if row.get("iteration") == t)
        for index in range(logged, len(done)):
            log.write(json.dumps({"iteration": t, "episode": index, "cost": -done[index]}) + "\n")


def _digest(batch) -> str:
    return hashlib.sha256(np.ascontiguousarray(batch, dtype=float).tobytes()).hexdigest()


def _read_json(path: Path) -> dict:
    """The episodes already run, per iteration: ``{"t": {"batch_sha256": str, "done": [cost...]}}``.
    Anything else (not ours, damaged, too large) is ignored: the episodes are run again rather
    than guessed."""
    if not path.exists():
        return {}
    try:
        value = parse_json(path.read_bytes(), what=str(path)) if path.stat().st_size <= JSON_CAP else None
    except RefusedFile:
        return {}
    if not isinstance(value, dict):
        return {}
    return {t: entry for t, entry in value.items()
            if isinstance(entry, dict) and isinstance(entry.get("batch_sha256"), str)
            and isinstance(entry.get("done"), list) and all(type(c) in (int, float) for c in entry["done"])}


def _rows(path: Path) -> list[dict]:
    """The log's rows (objects); a line cut by a crash, or anything not a row, is skipped."""
    rows = []
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                row = parse_json(line, what="a log line")
            except RefusedFile:
                continue
            if isinstance(row, dict):
                rows.append(row)
    return rows
