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
    unless its fingerprint is ``expected``."""
    import jax
    import jax.numpy as jnp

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
    if problem is not None:
        raise CheckpointError(f"{path} is not a valid checkpoint: {problem}")
    iterations = expected.get("iterations")
    if isinstance(iterations, int) and meta["next"] > iterations:
        raise CheckpointError(f"{path} is not a valid checkpoint: it is past the run's {iterations} iterations")
    if any(array.ndim == 0 or len(array) > meta["next"] for name, array in arrays.items()
           if name.startswith("history.") or name == "told"):
        raise CheckpointError(f"{path} is not a valid checkpoint: its history is longer than its {meta['next']} "
                              "iterations")
    history = {name: list(arrays.get(f"history.{name}", [])) for name in history_names}
    kept = {name: list(arrays.get(f"history.{name}", [])) for name in kept_names}
    if "told" in arrays:
        return Resumed(fresh_state, meta, history, kept, list(arrays["told"]))
    leaves, treedef = jax.tree_util.tree_flatten(fresh_state)
    key_leaves = meta.get("key_leaves")
    if not isinstance(key_leaves, list) or len(leaves) != len(key_leaves) \
            or any(f"leaf.{i}" not in arrays for i in range(len(leaves))):
        raise CheckpointError(f"{path} holds a state of another shape")
    restored = [jax.random.wrap_key_data(jnp.asarray(arrays[f"leaf.{i}"])) if is_key
                else jnp.asarray(arrays[f"leaf.{i}"], dtype=leaf.dtype)
                for i, (leaf, is_key) in enumerate(zip(leaves, key_leaves))]
    return Resumed(jax.tree_util.tree_unflatten(treedef, restored), meta, history, kept, [])
