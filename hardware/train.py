"""Training on a rig, one real episode at a time, with a checkpoint after every episode so that an
interruption (Ctrl-C, a lost cable, a crash) loses nothing: ``train`` resumes where it stopped.

Each iteration evaluates the mean first (its cost is the learning curve) and then the
optimizer's candidates, each in its own episode. The checkpoint (``checkpoint.npz``, replaced
atomically) holds the optimizer's state *before* the iteration's ``ask``, and the fitness of
the episodes of that iteration already run. ``ask`` is a pure function of that state, so on
resume the same candidates come back and only the episodes not yet run are run.
``episodes.jsonl`` gets one line per episode (iteration, index, cost) and is appended to; a
kill between a checkpoint and its line is repaired from the checkpoint on resume.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import numpy as np

from sigmascope.files import is_prng_key, write_atomically
from sigmascope.landscapes.base import Landscape

CHECKPOINT = "checkpoint.npz"
LOG = "episodes.jsonl"


def _save(path: Path, state, iteration: int, done: list[float]) -> None:
    import jax

    leaves = jax.tree_util.tree_leaves(state)
    arrays = {f"leaf{i}": np.asarray(jax.random.key_data(leaf) if is_prng_key(leaf) else leaf)
              for i, leaf in enumerate(leaves)}
    # a crash leaves the old checkpoint or the new one, never half of one
    write_atomically(path, lambda handle: np.savez(handle, iteration=iteration, done=np.asarray(done, dtype=float),
                                                   **arrays))


def _load(path: Path, fresh):
    import jax
    import jax.numpy as jnp

    data = np.load(path)
    leaves, treedef = jax.tree_util.tree_flatten(fresh)
    restored = [jax.random.wrap_key_data(jnp.asarray(data[f"leaf{i}"])) if is_prng_key(leaf)
                else jnp.asarray(data[f"leaf{i}"], dtype=leaf.dtype)
                for i, leaf in enumerate(leaves)]
    return jax.tree_util.tree_unflatten(treedef, restored), int(data["iteration"]), data["done"].tolist()


def train(landscape: Landscape, optimizer, iterations: int, out: Path, seed: int = 0, start=None,
          progress: Callable[[str], None] | None = None) -> list[float]:
    """``iterations`` of ask/tell of ``optimizer`` (an ``optimizers.Optimizer``: pure ask and tell,
    a JAX state) on ``landscape`` from ``start``, resuming from ``out`` if it holds a checkpoint;
    returns the cost of the mean at each iteration."""
    import jax
    import jax.numpy as jnp

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    theta0 = jnp.asarray(np.asarray(start if start is not None else landscape.start, dtype=float))
    optimizer = optimizer.for_landscape(landscape)  # per-layer rules take the policy's layers
    state = optimizer.init(theta0, seed)
    iteration, done = 0, []
    if (out / CHECKPOINT).exists():
        state, iteration, done = _load(out / CHECKPOINT, state)
        if progress:
            progress(f"resuming at iteration {iteration}, episode {len(done)} of it")
    key = jax.random.key(seed)
    rows = _rows(out / LOG)
    costs = {int(row["iteration"]): float(row["cost"]) for row in rows if row.get("episode") == 0}
    with open(out / LOG, "a", buffering=1) as log:
        # A kill between the checkpoint and its log line: the checkpoint is the truth.
        logged = sum(1 for row in rows if row.get("iteration") == iteration)
        for index in range(logged, len(done)):
            log.write(json.dumps({"iteration": iteration, "episode": index, "cost": -done[index]}) + "\n")
            if index == 0:
                costs[iteration] = -done[0]
        while iteration < iterations:
            if optimizer.uses_surrogate:
                guide = landscape.surrogate_gradient(state.mean, jax.random.fold_in(key, iteration))
                candidates, asked = optimizer.ask(state, guide)
            else:
                candidates, asked = optimizer.ask(state)
            batch = np.concatenate([np.asarray(state.mean)[None], np.asarray(candidates)])
            for index in range(len(done), len(batch)):
                fitness = float(landscape.fitness(batch[index][None], jax.random.fold_in(key, iteration))[0])
                done.append(fitness)
                _save(out / CHECKPOINT, state, iteration, done)
                log.write(json.dumps({"iteration": iteration, "episode": index, "cost": -fitness}) + "\n")
                if progress:
                    progress(f"iteration {iteration}, episode {index + 1}/{len(batch)}: cost {-fitness:.4g}")
            costs[iteration] = -done[0]
            state, _ = optimizer.tell(asked, candidates, jnp.asarray(done[1:]))
            iteration, done = iteration + 1, []
            _save(out / CHECKPOINT, state, iteration, done)
    return [costs[i] for i in sorted(costs)]


def _rows(path: Path) -> list[dict]:
    rows = []
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut by a crash
                continue
    return rows

