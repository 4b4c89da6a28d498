"""Update rules as optax transformations, with the learning rate (and momentum) injected as
state so that a fused run can vmap over them.

Optimizers here *maximize*: they hand optax the negated ascent direction, so optax's usual
descent convention applies unchanged.

- ``sgd``: fixed step along the gradient; with ``momentum`` mu the heavy-ball rule
  v <- mu v + g, step lr v (optax.trace). mu = 0 is plain gradient ascent, bit for bit.
- ``momentum``: the same heavy-ball rule, named for those who look for it; it needs a
  momentum > 0.
- ``adam``: Kingma & Ba (2015) with optax's defaults (b1 0.9, b2 0.999, eps 1e-8), as
  Salimans et al. (2017) use it for OpenAI-ES.
- ``fromage``: Bernstein et al. (2020), per-layer steps of relative size lr
  (``optimizers/fromage.py``), over the layers the optimizer is given (``layers``; the runners
  take them from the landscape), else over the whole vector as one layer.
- ``normalized``: a step of length lr along the gradient, lr g / (|g| + 1e-6): the update of
  DiffTaichi's mass-spring example and of Kurenkov & Maksudov's runs on it (lr 0.2), for
  gradient descent and both ES alike. It ignores the gradient's scale, so it is insensitive to
  beta and to fitness shaping.
"""

from __future__ import annotations

import jax.numpy as jnp
import optax

from sigmascope.optimizers.fromage import fromage

UPDATE_RULES = ("sgd", "momentum", "adam", "fromage", "normalized")
NORMALIZED_EPSILON = 1e-6  # the reference's guard against a zero gradient
WITH_MOMENTUM = ("sgd", "momentum")


def make_rule(name: str, layers=None, learning_rate: float = 0.0,
              momentum: float = 0.0) -> optax.GradientTransformation:
    """The transformation for ``name``, its hyperparameters injected into its state: optimizers
    set theirs there (see ``init``; they may be traced), and a caller that wants the rule at
    fixed values gives them here (a simulator stepping with the run's own rule, Kurenkov &
    Maksudov's Algorithm 2). ``layers``: parameters per layer, for the per-layer rule (fromage)."""
    if name in WITH_MOMENTUM:
        return optax.inject_hyperparams(optax.sgd)(learning_rate=learning_rate, momentum=momentum)
    if name == "adam":
        return optax.inject_hyperparams(optax.adam)(learning_rate=learning_rate)
    if name == "fromage":
        return optax.inject_hyperparams(fromage, static_args=("layers",))(learning_rate=learning_rate, layers=layers)
    if name == "normalized":
        return optax.inject_hyperparams(normalized)(learning_rate=learning_rate)
    raise ValueError(f"unknown update rule {name!r}; valid: {', '.join(UPDATE_RULES)}")


def normalized(learning_rate: float) -> optax.GradientTransformation:
    """Steps of length ``learning_rate`` (one global norm over the whole vector)."""

    def update(gradients, state, params=None):
        scale = learning_rate / (jnp.linalg.norm(gradients) + NORMALIZED_EPSILON)
        return -scale * gradients, state

    return optax.GradientTransformation(lambda params: optax.EmptyState(), update)


def init(rule: optax.GradientTransformation, params, **hyperparameters):
    """``rule.init(params)`` with the injected hyperparameters set (they may be traced)."""
    state = rule.init(params)
    injected = dict(state.hyperparams)
    for name, value in hyperparameters.items():
        if name in injected:
            injected[name] = jnp.asarray(value, dtype=params.dtype)
    return state._replace(hyperparams=injected)
