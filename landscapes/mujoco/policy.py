"""Policies as flat parameter vectors: linear and tanh MLPs, with Salimans et al. (2017)
observation normalization and optional discretized actions.

Layout of the parameter vector (documented here because robustness studies perturb it layer by
layer and people read it): for layer sizes (d_0, d_1, ..., d_L) the vector holds, layer after
layer, W_l as d_l rows of d_{l-1} (row-major, so W_l[i, j] = theta[offset + i d_{l-1} + j]) and
then b_l (d_l values). A linear policy is the MLP with no hidden layer. Hidden layers apply
tanh; the output layer is linear (tasks clip it to their action range), or tanh-squashed into
(-1, 1) with ``squash`` (Kurenkov & Maksudov's ``--smooth``: a clipped output has zero gradient
once it saturates, a squashed one keeps a small one). The pendulum's
8 -> 64 -> 64 -> 1 network has 8*64+64 + 64*64+64 + 64+1 = 4801 parameters (Kurenkov &
Maksudov 2021).

``Policy.act`` runs a whole population at once: thetas (P, n), observations (P, d_0) -> actions
(P, d_L), in numpy (the rollouts run in MuJoCo's C engine, no JAX in the loop);
``Policy.act_jax`` is the same maths for one policy in JAX (the differentiable surrogates).
Each row is computed on its own, so an action never depends on which other policies share the
batch: rollouts are deterministic whatever the batch or thread count.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sigmascope.landscapes.base import LandscapeError

OBSERVATION_CLIP = 5.0  # Salimans et al. 2017: normalized observations clipped to +-5
VARIANCE_FLOOR = 1e-2  # their RunningStat: std = sqrt(max(var, 1e-2))


class PolicyError(LandscapeError):
    """A parameter vector or observation of the wrong size, or an impossible policy (a
    landscape error: the command line reports it in one line, exit 2)."""


@dataclass(frozen=True)
class Policy:
    sizes: tuple[int, ...]  # (observation size, hidden widths..., action size)
    bins: int | None = None  # discretized actions: this many levels per action dimension
    action_low: float = -1.0  # the range discretized actions span
    action_high: float = 1.0
    dtype: str = "float64"  # of ``act``'s arithmetic; float32 halves a population's policy time
    squash: bool = False  # tanh on the output layer: actions in (-1, 1)

    def __post_init__(self) -> None:
        if len(self.sizes) < 2 or any(not isinstance(s, int) or s < 1 for s in self.sizes):
            raise PolicyError(f"layer sizes must be at least (inputs, outputs), all >= 1, got {self.sizes}")
        if self.bins is not None and self.bins < 2:
            raise PolicyError(f"discretized actions need at least 2 bins, got {self.bins}")
        if self.bins is not None and self.squash:
            raise PolicyError("discretized actions are already squashed; choose bins or squash, not both")

    @classmethod
    def linear(cls, observations: int, actions: int, **options) -> Policy:
        return cls((observations, actions), **options)

    @classmethod
    def mlp(cls, observations: int, hidden: Sequence[int], actions: int, **options) -> Policy:
        return cls((observations, *hidden, actions), **options)

    @property
    def layers(self) -> list[int]:
        """Parameters per layer (weights and bias together), in vector order: what per-layer
        robustness studies take (``robustness.perturbation_study(..., layers=...)``)."""
        return [fan_out * fan_in + fan_out for fan_in, fan_out in zip(self.sizes[:-1], self.sizes[1:])]

    @property
    def size(self) -> int:
        return sum(self.layers)

    def check(self, thetas) -> np.ndarray:
        thetas = np.asarray(thetas, dtype=float)
        if thetas.ndim == 1:
            thetas = thetas[None]
        if thetas.ndim != 2 or thetas.shape[1] != self.size:
            raise PolicyError(
                f"a policy of layer sizes {self.sizes} has {self.size} parameters; got an array of shape "
                f"{np.shape(thetas)}"
            )
        return thetas

    def unpack(self, thetas: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """[(W (P, d_l, d_{l-1}), b (P, d_l)) per layer], views into ``thetas`` (P, n) cast to
        the policy's dtype."""
        thetas = np.asarray(thetas, dtype=self.dtype)
        result, offset = [], 0
        for fan_in, fan_out in zip(self.sizes[:-1], self.sizes[1:]):
            weights = thetas[:, offset:offset + fan_out * fan_in].reshape(-1, fan_out, fan_in)
            offset += fan_out * fan_in
            result.append((weights, thetas[:, offset:offset + fan_out]))
            offset += fan_out
        return result

    def act(self, unpacked: list[tuple[np.ndarray, np.ndarray]], observations: np.ndarray) -> np.ndarray:
        """Actions (P, d_L) of P policies (``unpack``ed once per rollout) on P observations."""
        x = np.asarray(observations, dtype=self.dtype)
        for index, (weights, bias) in enumerate(unpacked):
            x = (weights @ x[..., None])[..., 0] + bias  # P small matrix-vector products, row by row
            if index < len(unpacked) - 1 or self.squash:
                x = np.tanh(x)
        return self._discretize(x, np) if self.bins else x

    def act_jax(self, theta, observation):
        """The same map for one policy in JAX: theta (n,), observation (d_0,) -> (d_L,)."""
        import jax.numpy as jnp

        x, offset = observation, 0
        count = len(self.sizes) - 1
        for index, (fan_in, fan_out) in enumerate(zip(self.sizes[:-1], self.sizes[1:])):
            weights = theta[offset:offset + fan_out * fan_in].reshape(fan_out, fan_in)
            offset += fan_out * fan_in
            x = weights @ x + theta[offset:offset + fan_out]
            offset += fan_out
            if index < count - 1 or self.squash:
                x = jnp.tanh(x)
        return self._discretize(x, jnp) if self.bins else x

    def _discretize(self, x, xp):
        """tanh-squash to [-1, 1], round to one of ``bins`` levels, map onto the action range
        (Salimans et al. 2017 discretized actions to make policies explore)."""
        level = xp.round((xp.tanh(x) + 1) / 2 * (self.bins - 1)) / (self.bins - 1)
        return self.action_low + (self.action_high - self.action_low) * level

    def initial(self, seed: int = 0, scale: float = 1.0, hidden_bias: float = 0.0,
                output_scale: float = 0.01) -> np.ndarray:
        """A starting vector: each weight matrix N(0, scale^2 / fan_in) (variance-preserving
        for tanh), the output layer's times ``output_scale`` so the first actions are small;
        hidden biases N(0, hidden_bias^2) (Kurenkov & Maksudov draw them N(0, 1): where the
        observation is zero at rest, zero biases would make rest a fixed point of every
        policy and of its gradient), the output bias zero."""
        rng = np.random.default_rng(seed)
        pieces = []
        for index, (fan_in, fan_out) in enumerate(zip(self.sizes[:-1], self.sizes[1:])):
            output = index == len(self.sizes) - 2
            gain = scale / np.sqrt(fan_in) * (output_scale if output else 1.0)
            weights = gain * rng.standard_normal(fan_out * fan_in)
            # Drawn only when asked, so the default start stays what older records hold.
            bias = hidden_bias * rng.standard_normal(fan_out) if hidden_bias and not output else np.zeros(fan_out)
            pieces += [weights, bias]
        return np.concatenate(pieces)


    def initial_uniform(self, seed: int = 0) -> np.ndarray:
        """A starting vector as PyTorch's ``nn.Linear`` draws one by default: every weight and
        bias of a layer uniform in (-1 / sqrt(fan_in), 1 / sqrt(fan_in)) (its Kaiming-uniform
        rule with a = sqrt(5)), the output layer included: the first actions are not small.
        Zhang et al. 2020's policies were PyTorch networks."""
        rng = np.random.default_rng(seed)
        pieces = []
        for fan_in, fan_out in zip(self.sizes[:-1], self.sizes[1:]):
            bound = 1.0 / np.sqrt(fan_in)
            pieces += [rng.uniform(-bound, bound, fan_out * fan_in), rng.uniform(-bound, bound, fan_out)]
        return np.concatenate(pieces)

@dataclass
class ObservationNormalizer:
    """Running mean and standard deviation of observations (Salimans et al. 2017).

    Normalized observation = clip((o - mean) / std, -5, 5), std = sqrt(max(var, 1e-2)). The
    statistics are *frozen* while a generation is evaluated and updated between generations
    from the observations of a fraction of its rollouts (``include``), so that all candidates
    of a generation see the same normalization.
    """

    size: int
    count: float = 1e-2  # Salimans' RunningStat starts with a tiny pseudo-count
    total: np.ndarray = field(default=None)
    total_squares: np.ndarray = field(default=None)

    def __post_init__(self) -> None:
        if self.total is None:
            self.total = np.zeros(self.size)
        if self.total_squares is None:
            self.total_squares = np.full(self.size, self.count)

    @property
    def mean(self) -> np.ndarray:
        return self.total / self.count

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(self.total_squares / self.count - self.mean**2, VARIANCE_FLOOR))

    def frozen(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean, std) to normalize with during one generation."""
        return self.mean.copy(), self.std.copy()

    def include(self, observations: np.ndarray) -> None:
        observations = np.asarray(observations, dtype=float).reshape(-1, self.size)
        self.include_sums(observations.sum(axis=0), (observations**2).sum(axis=0), len(observations))

    def include_sums(self, total: np.ndarray, total_squares: np.ndarray, count: float) -> None:
        """Add observations already summed (Salimans et al.'s workers send sums, not observations)."""
        self.total = self.total + np.asarray(total, dtype=float)
        self.total_squares = self.total_squares + np.asarray(total_squares, dtype=float)
        self.count += count

    def load(self, state: dict) -> None:
        """Take over the statistics of ``state`` (``state()``'s), e.g. from a checkpoint."""
        restored = ObservationNormalizer.from_state(state)
        if restored.size != self.size:
            raise ValueError(f"observation statistics of size {restored.size}, expected {self.size}")
        self.count, self.total, self.total_squares = restored.count, restored.total, restored.total_squares

    def state(self) -> dict:
        return {"count": self.count, "total": self.total.tolist(), "total_squares": self.total_squares.tolist()}

    @classmethod
    def from_state(cls, state: dict) -> ObservationNormalizer:
        """The statistics ``state()`` wrote, checked: a record's or a checkpoint's may come from
        someone else (``ValueError`` for sums that are not two vectors of one size, or a count
        that is not a finite number >= 0)."""
        total = np.asarray(state["total"], dtype=float)
        squares = np.asarray(state["total_squares"], dtype=float)
        count = float(state["count"])
        if total.ndim != 1 or squares.shape != total.shape or not np.isfinite(count) or count < 0:
            raise ValueError(f"observation statistics must be two vectors of one size and a count >= 0, got "
                             f"shapes {total.shape} and {squares.shape} and count {count}")
        return cls(total.size, count, total, squares)


def normalize(observations: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    return np.clip((observations - mean) / std, -OBSERVATION_CLIP, OBSERVATION_CLIP)


class NormalizedObservations:
    """What makes a policy task with observation normalization (Salimans et al. 2017) a
    ``Stateful`` landscape task: its state is its normalizer's running statistics. A task class
    mixes this in and provides ``normalizer``, ``learns`` (whether evaluations still update the
    statistics), ``name``, ``observation_size`` and ``with_statistics(normalizer)``: the same
    landscape evaluating with those statistics and never updating them."""

    def state(self) -> dict:
        return {"normalizer": self.normalizer.state()}

    def load_state(self, state: dict) -> None:
        if not self.learns:
            raise LandscapeError(f"landscape {self.name!r} is frozen at its statistics and learns no more")
        self.normalizer.load(state["normalizer"])

    def frozen(self, state: dict):
        """The same landscape evaluating with the statistics of ``state``, never updating them."""
        restored = ObservationNormalizer.from_state(state["normalizer"])
        if restored.size != self.observation_size:
            raise ValueError(f"observation statistics of size {restored.size}, {self.name} has {self.observation_size}")
        return self.with_statistics(restored)
