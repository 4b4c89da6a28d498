"""Episode seeds from JAX keys, for the landscapes whose episodes run outside JAX (``gym:``, the
pendulum rig, the humanoid).

Two ways a call can be keyed:

- ``episode_seeds(key, count)``: one key for a whole batch (an optimizer's generation), episode
  i takes the i-th of consecutive seeds from a base drawn from the key. The batch's owner decides
  what stands where, so a position is as good a name for an episode as any.
  The humanoid's generations take ``word_seeds(key, count)``, the same from the key's words
  without the hash (what its records have always used).
- ``point_seeds(keys, per_point)``: one key per point (``Landscape.fitness_per_point``), the
  episodes of point p drawn from ``keys[p]`` alone, so a point's score does not depend on what
  else shares the call. Robustness studies key perturbation i's evaluation r the same in every
  run (common random numbers) and alone or in any batch (issue 36).
"""

from __future__ import annotations

import numpy as np

SEED_SPAN = 2**62  # reset seeds are ints in [0, 2^62): gymnasium's and numpy's seeds take them


def key_words(key) -> np.ndarray:
    """A JAX key's data as uint32 words, whether ``key`` is a typed key, raw key data or a
    batch of either (the words on the last axis)."""
    from sigmascope.util.keys import is_prng_key

    if is_prng_key(key):
        import jax

        key = jax.random.key_data(key)
    return np.asarray(key, dtype=np.uint32)


def _base(words: np.ndarray) -> int:
    """A seed in [0, 2^62) hashed from one key's words by numpy's ``SeedSequence``, so that
    nearby keys (``key(1)``, ``key(2)``) give far apart seeds."""
    return int(np.random.SeedSequence(words.ravel().tolist()).generate_state(1, np.uint64)[0]) % SEED_SPAN


def episode_seeds(key, count: int) -> np.ndarray:
    """The ``count`` reset seeds (ints in [0, 2^62)) of one fitness call with evaluation ``key``
    (a JAX key, typed or raw): consecutive integers from a base drawn from the key, as
    ``mujoco/humanoid.py``'s episodes take theirs, but through numpy's ``SeedSequence`` hash;
    None gives 0 .. count - 1."""
    if key is None:
        return np.arange(count, dtype=np.int64)
    return (_base(key_words(key)) + np.arange(count, dtype=np.int64)) % SEED_SPAN


def point_seeds(keys, per_point: int = 1) -> np.ndarray:
    """(P * per_point,) reset seeds of P points keyed each by its own key (``keys``: P typed
    keys, or their data (P, words)): point p's episodes take ``episode_seeds(keys[p],
    per_point)``, whatever the other points."""
    words = key_words(keys)
    words = words.reshape(len(words), -1)
    return np.concatenate([episode_seeds(row, per_point) for row in words]) if len(words) else \
        np.zeros(0, np.int64)


def word_seeds(key, count: int) -> np.ndarray:
    """The humanoid's reset seeds of one generation from its evaluation key (the runner folds in
    the iteration): consecutive integers from a base made of the key's first and last words, so
    a run is reproducible and every generation sees fresh reset noise; None gives 0 .. count - 1."""
    if key is None:
        return np.arange(count, dtype=np.int64)
    words = key_words(key).astype(np.uint64).ravel()
    base = int(words[-1] ^ (words[0] << np.uint64(32))) % SEED_SPAN
    return (base + np.arange(count, dtype=np.int64)) % SEED_SPAN
