"""Telling a typed JAX PRNG key from an array: checkpoints store a key's leaves as its key data,
and the landscapes and optimizers take a seed, a key or raw key data alike. JAX is imported only
for a value that has a dtype, so importing this module costs nothing."""

from __future__ import annotations

from typing import Any


def is_prng_key(value: Any) -> bool:
    """Whether ``value`` is a typed JAX PRNG key (JAX is imported only for a value that has a dtype)."""
    if not hasattr(value, "dtype"):
        return False
    import jax

    return jax.dtypes.issubdtype(value.dtype, jax.dtypes.prng_key)
