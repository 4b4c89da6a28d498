"""A policy's outputs as actions of a gymnasium action space (``gym_env``'s landscapes and the
policy-gradient rollouts over them): argmax for a Discrete space; for a float Box, the outputs
scaled from [-1, 1] onto the bounds where both are finite (tanh-squashed, or clipped)."""

from __future__ import annotations

import numpy as np

from sigmascope.landscapes.base import LandscapeError


class ActionMap:
    """The policy's outputs (m, outputs) -> m actions of the env's action space (module docstring)."""

    def __init__(self, space, squash: bool):
        import gymnasium

        if isinstance(space, gymnasium.spaces.Discrete):
            self.discrete, self.squash = True, False  # argmax ignores a monotone squash
            self.n, self.start = int(space.n), int(space.start)
            self.outputs = self.n
        elif isinstance(space, gymnasium.spaces.Box) and np.issubdtype(space.dtype, np.floating):
            self.discrete, self.squash, self.shape = False, bool(squash), tuple(space.shape)
            self.low, self.high = np.asarray(space.low, float).ravel(), np.asarray(space.high, float).ravel()
            finite = np.isfinite(self.low) & np.isfinite(self.high)
            low, high = np.where(finite, self.low, 0.0), np.where(finite, self.high, 0.0)
            self.centre, self.half_width = (high + low) / 2, np.where(finite, (high - low) / 2, 1.0)
            self.outputs = int(np.prod(self.shape, dtype=np.int64))
        else:
            raise LandscapeError(f"unsupported action space {space}: a gymnasium landscape acts in a float Box "
                                 "or a Discrete space")

    def __call__(self, outputs: np.ndarray) -> list:
        if self.discrete:
            return (np.argmax(outputs, axis=1) + self.start).tolist()
        actions = self.centre + self.half_width * outputs
        if not self.squash:
            actions = np.clip(actions, self.low, self.high)
        return list(actions.reshape(len(outputs), *self.shape))

    def constants(self) -> dict:
        if self.discrete:
            return {"space": "Discrete", "n": self.n, "start": self.start, "map": "start + argmax(y)"}
        low, high = ([float(v) if np.isfinite(v) else None for v in bound] for bound in (self.low, self.high))
        return {"space": "Box", "shape": list(self.shape), "low": low, "high": high,  # JSON: None where unbounded
                "map": "(high + low) / 2 + (high - low) / 2 * y where both bounds are finite, else y"
                       + ("" if self.squash else "; clipped to [low, high]")}
