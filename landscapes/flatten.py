"""A policy trained elsewhere as the flat parameter vector of a sigmascope landscape (``--theta``).

sigmascope's policies (``mujoco/policy.py``; docs/mujoco.md, "Policies") are one vector holding,
layer after layer for layer sizes (d_0, ..., d_L), W_l as d_l rows of d_{l-1} (row-major) and
then b_l: y = W_l x + b_l, tanh between layers. ``flatten_policy`` builds that vector from

- a list of (W, b) pairs, input layer first, W either (out, in) (sigmascope's and PyTorch's
  ``nn.Linear.weight``) or (in, out) (a Flax ``Dense`` kernel, a Keras ``Dense`` kernel);
- a mapping of ``<layer>.weight`` / ``<layer>.bias`` arrays in layer order: a PyTorch
  ``state_dict`` saved with numpy (``np.savez(path, **{k: v.numpy() for k, v in
  model.state_dict().items()})``, then ``np.load(path)``: keys ``0.weight``, ``0.bias``,
  ``2.weight``, ... of an ``nn.Sequential``, in the order they were saved).

The orientation is detected only where the shapes leave one reading: a non-square W fits one of
(out, in) and (in, out) by its bias (or by the landscape's sizes), and the whole list takes the
orientation its non-square matrices agree on. A policy whose every matrix is square needs
``weights="out_in"`` or ``weights="in_out"``. Only the weights: activations are sigmascope's
(tanh hidden layers; the output as the landscape maps it), and a policy trained with other
activations or with observation normalization acts differently under the same weights.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from sigmascope.landscapes.base import Landscape, LandscapeError

ORIENTATIONS = ("out_in", "in_out")  # W as (d_l, d_{l-1}): ours, PyTorch's; (d_{l-1}, d_l): Flax's, Keras's


def flatten_policy(layers, like: Landscape | Sequence[int] | None = None, weights: str = "auto") -> np.ndarray:
    """The flat float64 parameter vector (n,) of ``layers`` (a list of (W, b) pairs, or a
    mapping of ``<layer>.weight`` / ``<layer>.bias`` arrays in layer order; module docstring),
    in sigmascope's layout: ``np.save`` it and pass it as ``--theta``.

    ``like``: a policy landscape (``gym:``, ``jax:``, the MuJoCo tasks: its ``policy_sizes``)
    or layer sizes (d_0, ..., d_L) that the weights must fit; a mismatch is one
    ``LandscapeError`` naming the first layer that differs. ``weights``: "auto" (detected where
    unambiguous), "out_in" or "in_out"."""
    if weights not in ("auto", *ORIENTATIONS):
        raise LandscapeError(f"weights must be 'auto', 'out_in' (PyTorch's, sigmascope's) or 'in_out' (Flax's, "
                             f"Keras's kernels), got {weights!r}")
    pairs = _pairs(layers)
    sizes = _sizes(like)
    if sizes is not None and len(sizes) - 1 != len(pairs):
        raise LandscapeError(f"the landscape's policy has {len(sizes) - 1} layer(s) (sizes {tuple(sizes)}); got "
                             f"{len(pairs)} (W, b) pair(s)")
    orientation = weights if weights != "auto" else _orientation(pairs, sizes)
    flat, previous = [], None
    for index, (label, w, b) in enumerate(pairs):
        w = w if orientation == "out_in" else w.T
        if w.shape[0] != len(b):
            raise LandscapeError(f"{label}: W read as (out, in) is {w.shape}, its bias has {len(b)} values: they "
                                 f"disagree (weights={orientation!r})")
        if previous is not None and w.shape[1] != previous:
            raise LandscapeError(f"{label}: takes {w.shape[1]} inputs, the layer before gives {previous}")
        if sizes is not None and w.shape != (sizes[index + 1], sizes[index]):
            raise LandscapeError(f"{label}: W is {w.shape} as (out, in); the landscape's layer {index} is "
                                 f"{(sizes[index + 1], sizes[index])} (policy sizes {tuple(sizes)})")
        flat += [w.ravel(), b]
        previous = w.shape[0]
    return np.concatenate(flat)


def _pairs(layers) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(label for errors, W 2-D, b 1-D) per layer, finite float64."""
    if isinstance(layers, Mapping):
        named = _from_mapping(layers)
    elif isinstance(layers, Sequence) and not isinstance(layers, (str, bytes)):
        named = []
        for index, pair in enumerate(layers):
            if not (isinstance(pair, Sequence) and len(pair) == 2):
                raise LandscapeError(f"layer {index}: expected a (W, b) pair, got {type(pair).__name__}")
            named.append((f"layer {index}", *pair))
    else:
        raise LandscapeError(f"expected a list of (W, b) pairs or a mapping of '<layer>.weight' arrays, got "
                             f"{type(layers).__name__}")
    if not named:
        raise LandscapeError("no layers given")
    checked = []
    for label, w, b in named:
        w, b = np.asarray(w, dtype=float), np.asarray(b, dtype=float)
        if w.ndim != 2 or b.ndim != 1:
            raise LandscapeError(f"{label}: W must be a matrix and b a vector, got shapes {w.shape} and {b.shape}")
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise LandscapeError(f"{label}: holds non-finite values")
        checked.append((label, w, b))
    return checked


def _from_mapping(arrays: Mapping) -> list[tuple[str, object, object]]:
    """A ``state_dict``'s layers in key order: each prefix's ``weight`` and ``bias``."""
    prefixes: dict[str, dict[str, object]] = {}
    for key in arrays:
        prefix, dot, suffix = str(key).rpartition(".")
        if suffix not in ("weight", "bias"):
            raise LandscapeError(f"key {key!r} is not a layer's weight or bias: a sigmascope policy holds only "
                                 "linear layers (tanh between them)")
        prefixes.setdefault(prefix if dot else "", {})[suffix] = arrays[key]
    named = []
    for prefix, parts in prefixes.items():
        dotted = f"{prefix}." if prefix else ""
        if set(parts) != {"weight", "bias"}:
            missing = ({"weight", "bias"} - set(parts)).pop()
            raise LandscapeError(f"layer {prefix!r} has no {dotted}{missing}: every layer of a sigmascope policy has "
                                 "both (a layer without a bias: pass zeros)")
        named.append((f"layer {len(named)} ({dotted}weight)", parts["weight"], parts["bias"]))
    return named


def _sizes(like) -> tuple[int, ...] | None:
    if like is None:
        return None
    if isinstance(like, Landscape):
        sizes = like.constants.get("policy_sizes")
        if sizes is None:
            raise LandscapeError(f"the landscape {like.name!r} has no policy (no policy_sizes in its constants)")
        return tuple(int(s) for s in sizes)
    return tuple(int(s) for s in like)


def _orientation(pairs, sizes) -> str:
    """The one orientation every layer's shapes allow, or a one-line error."""
    possible = set(ORIENTATIONS)
    for index, (label, w, b) in enumerate(pairs):
        out, fan_in = (sizes[index + 1], sizes[index]) if sizes is not None else (len(b), None)
        fits = {name for name, shape in (("out_in", w.shape), ("in_out", w.shape[::-1]))
                if shape[0] == out and (fan_in is None or shape[1] == fan_in)}
        if not fits:
            expected = f"({out}, {fan_in})" if fan_in is not None else f"({out}, ?)"
            raise LandscapeError(f"{label}: W is {w.shape}, which fits neither (out, in) = {expected} nor its "
                                 "transpose")
        if not fits & possible:
            raise LandscapeError(f"{label}: W is {w.shape}, read the other way round from the layers before it")
        possible &= fits
    if len(possible) > 1:
        raise LandscapeError("every W is square, so its orientation cannot be told: pass weights='out_in' "
                             "(PyTorch's nn.Linear, sigmascope's) or weights='in_out' (Flax's, Keras's kernels)")
    return possible.pop()
