"""Checkpoints of an ask/tell run, so that a killed run resumes to the record it would have made.

A checkpoint is one ``.npz`` file (no pickle) replaced atomically (temporary file, fsync,
rename): a kill leaves the previous checkpoint or the new one. It holds

- ``meta``: JSON with the format and version, the run it belongs to (``fingerprint``: the
  landscape and optimizer configs, seed, start, budget and recording options; a checkpoint
  of another run is refused), the next iteration, the stopping counter, the seconds spent so
  far, the stateful landscape's state and the backend's events;
- ``history.<name>``: the record's per-iteration arrays so far, and the kept populations;
- the optimizer's state after the last ``tell``, as its pytree leaves (``leaf.<i>``; PRNG keys
  as their key data). The leaves go back into the tree of a fresh ``init``: the same optimizer
  always has the same tree.
- An optimizer whose state is not a pytree (CMA-ES holds pycma's object) is resumed by replay:
  the checkpoint keeps every population's fitness (``told``), and resuming asks and tells them
  again without evaluating anything; pycma is deterministic, so it ends in the same state.

Randomness needs nothing more: iteration t draws from ``fold_in(key, t)`` (or a hash of key and
t), so the resumed run draws what the uninterrupted one would have.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from sigmascope.optimizers import record_schema
from sigmascope.optimizers.base import OptimizerError
from sigmascope.util.files import RefusedFile, canonical_json, parse_json, read_npz, write_atomically
from sigmascope.util.keys import is_prng_key

FORMAT = "sigmascope-checkpoint"
VERSION = 1


# What the driver reads of a checkpoint's meta, beyond its format and fingerprint.
_META = record_schema.fields({"next": record_schema.integer(0), "reached": record_schema.integer(0),
                              "seconds": record_schema.number,
                              "events": record_schema.list_of(record_schema.fields({})),
                              "landscape_state": record_schema.optional(record_schema.fields({}))})


class CheckpointError(OptimizerError):
    """A checkpoint that is unreadable, of another version, or of another run."""


class Resumed(NamedTuple):
    state: Any
    meta: dict
    history: dict[str, list]
    kept: dict[str, list]
    told: list


def fingerprint(landscape_config: dict, optimizer_config: dict, seed: int, start, options: dict) -> dict:
    """What makes two runs the same run (JSON)."""
    start = np.ascontiguousarray(np.asarray(start, dtype=float))
    return {"landscape": landscape_config, "optimizer": optimizer_config, "seed": int(seed),
            "start_sha256": hashlib.sha256(start.tobytes()).hexdigest(), **options}


def save(path: Path, meta: dict, state, history: dict[str, list], kept: dict[str, list], told: list | None) -> None:
    import jax

    arrays: dict[str, np.ndarray] = {}
    keys = []
    if told is None:
        for i, leaf in enumerate(jax.tree_util.tree_leaves(state)):
            is_key = is_prng_key(leaf)
            keys.append(is_key)
            arrays[f"leaf.{i}"] = np.asarray(jax.random.key_data(leaf) if is_key else leaf)
    else:
        arrays["told"] = np.asarray(told, dtype=float)
    for name, values in {**history, **kept}.items():
        if values:
            arrays[f"history.{name}"] = np.stack([np.asarray(v) for v in values])
    meta = {"format": FORMAT, "version": VERSION, **meta, "key_leaves": keys}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, lambda handle: np.savez(handle, meta=np.asarray(json.dumps(meta, allow_nan=True)), **arrays))


def load(path: Path, fresh_state, expected: dict, history_names, kept_names) -> Resumed:
    """The checkpoint at ``path``, its state put into the tree of ``fresh_state``; refused
    unless its fingerprint is ``expected`` and every array has the shape and dtype the run would
    have given it (``check_history``, ``check_leaves``): a checkpoint may come from someone else."""
    import jax

    try:  # a checkpoint may come with a folder from someone else: bounded as records are
        arrays = read_npz(path, stored=True, kinds="biufU")
        meta = parse_json(str(arrays.pop("meta")), what="its meta") if "meta" in arrays else None
    except RefusedFile as error:
        raise CheckpointError(f"{path} is not a readable checkpoint ({error})") from None
    except OSError as error:
        raise CheckpointError(f"{path} is not a readable checkpoint ({error.strerror or error})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise CheckpointError(f"{path} is not a sigmascope checkpoint of version {VERSION}")
    if canonical_json(meta.get("fingerprint")) != canonical_json(expected):
        raise CheckpointError(f"{path} belongs to another run (other landscape, optimizer, seed, start or budget)")
    problem = record_schema.check(meta, "checkpoint meta", _META)
    iterations = expected.get("iterations")
    if problem is None and isinstance(iterations, int) and meta["next"] > iterations:
        problem = f"it is past the run's {iterations} iterations"
    leaves, treedef = jax.tree_util.tree_flatten(fresh_state)
    replayed = not all(isinstance(leaf, _ARRAY_LIKE + (jax.Array,)) for leaf in leaves)  # an engine object
    problem = problem or check_history(arrays, meta["next"], expected, [*history_names, *kept_names])
    if problem is None and replayed:
        problem = _check_told(arrays.get("told"), meta["next"], _replay_width(fresh_state, expected))
    elif problem is None:
        problem = "told" in arrays and "it replays an engine, and this optimizer's state is restored from its leaves"
        problem = problem or check_leaves(arrays, leaves, meta.get("key_leaves"))
    if problem:
        raise CheckpointError(f"{path} is not a valid checkpoint: {problem}")
    history = {name: list(arrays.get(f"history.{name}", [])) for name in history_names}
    kept = {name: list(arrays.get(f"history.{name}", [])) for name in kept_names}
    if replayed:
        return Resumed(fresh_state, meta, history, kept, list(arrays["told"]))
    restored = [_restored(arrays[f"leaf.{i}"], leaf) for i, leaf in enumerate(leaves)]
    return Resumed(jax.tree_util.tree_unflatten(treedef, restored), meta, history, kept, [])


# -- what a checkpoint's arrays must be ------------------------------------------------------

_ARRAY_LIKE = (np.ndarray, np.generic, bool, int, float)
_REAL, _INTEGER = "iuf", "iu"  # dtype kinds: numbers, and counts or iteration indices
# The recorder's arrays, by name: their dtype kinds and their shape after the iteration axis,
# given the landscape's dimension n and the kept populations' size P (None: any, the same in all).
_HISTORY = {"mean": (_REAL, ("n",)), "fitness": (_REAL, ()), "expected_fitness": (_REAL, ()),
            "sigma": (_REAL, ()), "wall_time": (_REAL, ()), "evaluations": (_INTEGER, ()),
            "nonfinite": (_INTEGER, ()), "population": (_REAL, ("P", "n")), "population_fitness": (_REAL, ("P",)),
            "population_iterations": (_INTEGER, ())}


def _count(every, done: int) -> int:
    """How many of iterations 0 .. done - 1 are multiples of ``every`` (0: none is kept)."""
    return -(-done // every) if isinstance(every, int) and every > 0 else 0


def check_history(arrays: dict, done: int, expected: dict, names) -> str | None:
    """The first problem with the record so far (``history.<name>``), or None. Each array must be
    numbers in the shape ``Recorder.until(done)`` stacks: one row per iteration done (per kept
    mean, per kept population), of the fingerprint's landscape dimension; a missing array is
    an empty record."""
    strings = sorted(name for name, array in arrays.items() if array.dtype.kind == "U")
    if strings:
        return f"{strings[0]} holds strings (only the meta may)"
    landscape = expected.get("landscape")
    dimension = landscape.get("dimension") if isinstance(landscape, dict) else None
    rows = {"mean": _count(expected.get("mean_every", 1), done)}
    for name in ("population", "population_fitness", "population_iterations"):
        rows[name] = _count(expected.get("population_every", 0), done)
    sizes = {"n": dimension} if isinstance(dimension, int) else {}
    for name in names:
        kinds, tail = _HISTORY.get(name, (_REAL, None))
        array = arrays.get(f"history.{name}")
        count = rows.get(name, done)
        if array is None:
            if count:
                return f"it lacks history.{name}, of its {done} iterations"
            continue
        if array.dtype.kind not in kinds:
            return f"history.{name} holds {array.dtype}, not {'integers' if kinds == _INTEGER else 'numbers'}"
        if tail is None:
            continue
        shape = (count, *(sizes.setdefault(size, array.shape[i + 1] if array.ndim > i + 1 else None)
                          for i, size in enumerate(tail)))
        if array.shape != shape:
            return f"history.{name} has shape {array.shape}, not the {shape} of {done} iterations"
    every, iterations = expected.get("population_every"), arrays.get("history.population_iterations")
    if iterations is not None and rows["population_iterations"] and not np.array_equal(
            iterations, np.arange(0, done, every)):
        return "history.population_iterations are not the iterations whose populations are kept"
    return None


def _check_told(told, done: int, width: int | None) -> str | None:
    """``told``: the fitness of every population told, one row of the population size per iteration."""
    if told is None:
        return "it lacks told, the populations' fitness an engine is resumed by replaying"
    if told.dtype.kind not in _REAL:
        return f"told holds {told.dtype}, not numbers"
    if done == 0 and told.size == 0:
        return None
    if told.ndim != 2 or told.shape[0] != done or (width is not None and told.shape[1] != width):
        wanted = f"({done}, {width if width is not None else 'P'})"
        return f"told has shape {told.shape}, not the {wanted} of {done} iterations"
    return None


def _replay_width(fresh_state, expected: dict) -> int | None:
    """The population size of an engine resumed by replay: the optimizer's ``population_size``,
    or the engine's own default (pycma's ``popsize``)."""
    optimizer = expected.get("optimizer")
    size = optimizer.get("population_size") if isinstance(optimizer, dict) else None
    if isinstance(size, int) and not isinstance(size, bool):
        return size
    engine = getattr(getattr(fresh_state, "memory", None), "strategy", None)
    size = getattr(engine, "popsize", None)
    return int(size) if isinstance(size, (int, np.integer)) else None


def check_leaves(arrays: dict, leaves: list, key_leaves) -> str | None:
    """The first problem with the state's leaves (``leaf.<i>``), or None: ``key_leaves`` says
    which fresh leaves are PRNG keys, and each leaf has the shape and dtype kind of the fresh
    one (a key: its key data's shape and dtype)."""
    import jax

    keys = [is_prng_key(leaf) for leaf in leaves]
    if not isinstance(key_leaves, list) or any(not isinstance(flag, bool) for flag in key_leaves):
        return "its meta's key_leaves is not a list of booleans"
    if key_leaves != keys:
        return f"its key_leaves {key_leaves} do not say which of the state's {len(leaves)} leaves are keys"
    for i, (leaf, is_key) in enumerate(zip(leaves, keys)):
        array = arrays.get(f"leaf.{i}")
        if array is None:
            return f"it lacks leaf.{i} of the state's {len(leaves)} leaves"
        like = np.asarray(jax.random.key_data(leaf)) if is_key else leaf
        shape, dtype = np.shape(like), _dtype(like)
        if array.shape != shape or (array.dtype != dtype if is_key else array.dtype.kind != dtype.kind):
            what = "key data" if is_key else "leaf"
            return f"leaf.{i} holds {array.dtype}{list(array.shape)}, the state's {what} is {dtype}{list(shape)}"
    return None


def _restored(array: np.ndarray, leaf):
    import jax
    import jax.numpy as jnp

    if is_prng_key(leaf):
        return jax.random.wrap_key_data(jnp.asarray(array), impl=jax.random.key_impl(leaf))
    return jnp.asarray(array, dtype=_dtype(leaf))


def _dtype(leaf) -> np.dtype:
    return np.dtype(leaf.dtype) if hasattr(leaf, "dtype") else np.asarray(leaf).dtype
