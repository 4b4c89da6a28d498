"""A shared noise table and counter-based offsets into it (Salimans et al. 2017, section 2.1).

OpenAI-ES draws each perturbation as a slice of one fixed table of standard normals, at an
offset chosen per (run, iteration, candidate). Salimans et al. do this so that workers exchange
only offsets and returns; sigmascope does it also because it keeps ``jax.random`` out of the
compiled loop: a vmapped normal generator inside ``lax.scan`` costs about a second of XLA
compilation per fused program, an integer hash almost nothing.

- The table: ``TABLE_SEED``-seeded numpy PCG64 standard normals, float32, generated once per
  process and size (numpy, not JAX, so any worker can rebuild it bit for bit without JAX).
- The offsets: a murmur3-style 32-bit finalizer hash of the run's key words, the iteration and
  the candidate index, reduced modulo the number of valid offsets L (the modulo makes some
  offsets likelier than others by at most L / 2^32: 1/4096 at 2^20 entries, 1/64 at 2^26).
- The size: by default it grows with the parameter count n (``table_size``): the smallest power
  of two holding 256 n numbers, at least 2^20 (4 MiB) and at most 2^28 (1 GiB; Salimans et al.
  used 250 million). Two candidates share an offset, and so their whole perturbation, with
  probability about 1 / (table - n) per pair; a 2^20 table for a 166k-parameter policy (256-256
  on the humanoid) leaves 880k offsets, so a generation of 2000 pairs would hold about two such
  twins; its 2^26 table (256 MiB) leaves 67 million.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

TABLE_SEED = 20170310  # Salimans et al.'s arXiv date; any fixed value would do
DEFAULT_SIZE = 1 << 20  # the smallest table: 4 MiB of float32, for 2-D work and small policies
MAX_SIZE = 1 << 28  # 1 GiB of float32
PER_PARAMETER = 256  # table entries per parameter


def table_size(dimension: int) -> int:
    """The table's default length for ``dimension`` parameters: the smallest power of two of
    at least ``PER_PARAMETER * dimension`` entries, between ``DEFAULT_SIZE`` and ``MAX_SIZE``."""
    wanted = max(DEFAULT_SIZE, PER_PARAMETER * int(dimension))
    return min(MAX_SIZE, 1 << (wanted - 1).bit_length())


@functools.lru_cache(maxsize=4)
def noise_table(size: int = DEFAULT_SIZE) -> np.ndarray:
    """The shared table of ``size`` float32 standard normals (read-only)."""
    table = np.random.default_rng(TABLE_SEED).standard_normal(size, dtype=np.float32)
    table.flags.writeable = False
    return table


def _mix(x):
    """murmur3's 32-bit finalizer: every input bit affects every output bit."""
    x = x ^ (x >> 16)
    x = x * jnp.uint32(0x85EBCA6B)
    x = x ^ (x >> 13)
    x = x * jnp.uint32(0xC2B2AE35)
    return x ^ (x >> 16)


def offsets(key, iteration, count: int, limit: int):
    """``count`` pseudo-random offsets in [0, limit) for this run's ``key`` and ``iteration``."""
    words = jax.random.key_data(key).reshape(-1).astype(jnp.uint32)
    stream = _mix(words[0] ^ _mix(words[-1] + jnp.uint32(0x9E3779B9) * jnp.asarray(iteration, jnp.uint32)))
    index = jnp.arange(count, dtype=jnp.uint32)
    hashed = _mix(stream ^ _mix(index * jnp.uint32(0x27D4EB2F) + jnp.uint32(0x165667B1)))
    return (hashed % jnp.uint32(limit)).astype(jnp.int32)


def slices(table, starts, length: int, dtype):
    """Rows ``table[s : s + length]`` for each start: shape (len(starts), length)."""
    return jnp.asarray(table)[starts[:, None] + jnp.arange(length)].astype(dtype)


@jax.jit
def perturbed(mean, sigma, eps):
    """``mean + sigma * eps``: OpenES's candidates. Compiled, XLA fuses it into one multiply-add
    per entry (one rounding, which numpy's multiply-then-add does not reproduce), so a worker
    that rebuilds candidates from noise indices with this function gets them bit for bit."""
    return mean + sigma * eps


@functools.partial(jax.jit, static_argnums=(2, 3, 4))
def draws(key, iteration, count: int, limit: int, antithetic: bool):
    """(starts, signs) of OpenES's ``count`` candidates at ``iteration``: candidate i is
    ``perturbed(mean, sigma, signs[i] * table[starts[i]:starts[i] + n])``."""
    pairs = count // 2 if antithetic else count
    starts = offsets(key, iteration, pairs, limit)
    if not antithetic:
        return starts, jnp.ones(count, jnp.int8)
    return jnp.concatenate([starts, starts]), jnp.concatenate([jnp.ones(pairs, jnp.int8), -jnp.ones(pairs, jnp.int8)])
