"""Update rules: Fromage against its formula (Bernstein et al. 2020), and the rule names."""

import jax.numpy as jnp
import numpy as np
import pytest

from sigmascope import landscapes, optimizers
from sigmascope.optimizers import OpenES, OptimizerError, updates
from sigmascope.optimizers.fromage import fromage


def fromage_by_hand(p, g, lr):
    if np.linalg.norm(p) == 0 or np.linalg.norm(g) == 0:
        return p - lr * g
    return (p - lr * g * np.linalg.norm(p) / np.linalg.norm(g)) / np.sqrt(1 + lr**2)


def test_fromage_matches_the_formula_per_segment():
    rng = np.random.default_rng(0)
    p, g = rng.normal(size=7), rng.normal(size=7)
    p[5:] = 0.0  # a layer at zero takes a plain SGD step
    segments = ((0, 3), (3, 5), (5, 7))
    rule = fromage(0.1, segments)
    step, _ = rule.update(jnp.asarray(g), rule.init(jnp.asarray(p)), jnp.asarray(p))
    expected = np.concatenate([fromage_by_hand(p[a:b], g[a:b], 0.1) for a, b in segments])
    np.testing.assert_allclose(np.asarray(jnp.asarray(p) + step), expected, rtol=1e-12)
    # The step's size is relative to the layer, not to the gradient: scaling g changes nothing.
    big, _ = rule.update(jnp.asarray(g) * 1e6, rule.init(jnp.asarray(p)), jnp.asarray(p))
    np.testing.assert_allclose(np.asarray(big[:5]), np.asarray(step[:5]), rtol=1e-9)


def test_fromage_refuses_segments_that_miss_parameters():
    rule = fromage(0.1, ((0, 2),))
    with pytest.raises(ValueError, match="cover 2 of 3"):
        rule.update(jnp.ones(3), rule.init(jnp.ones(3)), jnp.ones(3))


@pytest.mark.parametrize("rule", updates.UPDATE_RULES)
def test_every_rule_drives_es_uphill(rule):
    momentum = 0.9 if rule == "momentum" else 0.0
    es = OpenES(sigma=0.05, population_size=20, learning_rate=0.01, update=rule, momentum=momentum, shaping="none")
    record = optimizers.run(es, landscapes.get("narrowing-path"), 60, start=[-0.8, 0.0])
    assert record.final_fitness > record.fitness[0]


def test_momentum_rule_needs_a_momentum():
    with pytest.raises(OptimizerError, match="needs a momentum > 0"):
        OpenES(update="momentum")
    with pytest.raises(OptimizerError, match="momentum applies to the sgd"):
        OpenES(update="fromage", momentum=0.5)


def test_the_normalized_rule_steps_a_fixed_length_whatever_the_gradients_scale():
    """DiffTaichi's and Kurenkov & Maksudov's update: theta <- theta + lr g / (|g| + 1e-6)."""
    rule = updates.make_rule("normalized")
    params = jnp.zeros(4)
    state = updates.init(rule, params, learning_rate=0.2)
    for scale in (1e-3, 1.0, 1e4):
        gradient = scale * jnp.array([3.0, 0.0, -4.0, 0.0])  # optax convention: a loss gradient
        step, _ = rule.update(gradient, state, params)
        np.testing.assert_allclose(step, -0.2 * gradient / (5 * scale + updates.NORMALIZED_EPSILON), rtol=1e-12)
    step, _ = rule.update(jnp.zeros(4), state, params)
    assert np.all(step == 0)  # a zero gradient: no step, no NaN


def test_the_command_line_offers_every_update_rule():
    from sigmascope import cli

    parser = cli.build_parser()
    action = next(a for sub in parser._subparsers._group_actions for name, p in sub.choices.items() if name == "run"
                  for a in p._actions if "--update" in a.option_strings)
    assert tuple(action.choices) == updates.UPDATE_RULES
