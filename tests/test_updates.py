"""Update rules: Fromage against its formula (Bernstein et al. 2020), and the rule names."""

import jax.numpy as jnp
import numpy as np
import pytest

from sigmascope import landscapes, optimizers
from sigmascope.optimizers import OpenES, OptimizerError, updates
from sigmascope.optimizers.fromage import fromage


def fromage_by_hand(p, g, lr):
    """Kurenkov & Maksudov's update_layer_weights_fromage (and Bernstein et al.'s Fromage.step),
    transcribed for one layer: the plain step where a norm is 0, and the division always."""
    p_norm, g_norm = np.linalg.norm(p), np.linalg.norm(g)
    step = g * p_norm / g_norm if p_norm > 0 and g_norm > 0 else g
    return (p - lr * step) / np.sqrt(1 + lr**2)


def test_fromage_matches_the_reference_per_layer():
    rng = np.random.default_rng(0)
    p, g = rng.normal(size=7), rng.normal(size=7)
    p[5:] = 0.0  # a layer at zero takes a plain step, divided all the same
    layers = (3, 2, 2)
    rule = fromage(0.1, layers)
    step, _ = rule.update(jnp.asarray(g), rule.init(jnp.asarray(p)), jnp.asarray(p))
    bounds = np.cumsum((0,) + layers)
    expected = np.concatenate([fromage_by_hand(p[a:b], g[a:b], 0.1) for a, b in zip(bounds[:-1], bounds[1:])])
    np.testing.assert_allclose(np.asarray(jnp.asarray(p) + step), expected, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(p[5:] + step[5:]), -0.1 * g[5:] / np.sqrt(1.01), rtol=1e-12)
    # The step's size is relative to the layer, not to the gradient: scaling g changes nothing.
    big, _ = rule.update(jnp.asarray(g) * 1e6, rule.init(jnp.asarray(p)), jnp.asarray(p))
    np.testing.assert_allclose(np.asarray(big[:5]), np.asarray(step[:5]), rtol=1e-9)
    # Each layer moves by the same fraction of its own norm, however large it is.
    p[3:5] *= 1000.0
    step, _ = rule.update(jnp.asarray(g), rule.init(jnp.asarray(p)), jnp.asarray(p))
    relative = [np.linalg.norm(step[a:b] + p[a:b] * (1 - 1 / np.sqrt(1.01))) / np.linalg.norm(p[a:b])
                for a, b in ((0, 3), (3, 5))]
    np.testing.assert_allclose(relative, 0.1 / np.sqrt(1.01), rtol=1e-9)


def test_fromage_refuses_layers_that_miss_parameters():
    rule = fromage(0.1, (2,))
    with pytest.raises(ValueError, match="layers hold 2 parameters, the vector 3"):
        rule.update(jnp.ones(3), rule.init(jnp.ones(3)), jnp.ones(3))
    with pytest.raises(OptimizerError, match="layers apply to the fromage update rule only"):
        OpenES(update="adam", layers=(2, 1))


def test_the_runners_give_fromage_the_landscapes_layers():
    """A landscape that names its layers (a policy's: weights and bias of each layer) gets
    per-layer Fromage steps from both runners, and the record says which layers."""
    tilted = landscapes.Landscape(name="tilted", description="linear", dimension=5, start=(1.0, 2.0, -1.0, 30.0, 40.0),
                                  fitness_fn=lambda thetas, key: thetas @ jnp.array([1.0, -1.0, 2.0, 1.0, 1.0]),
                                  constants={"layers": [3, 2]})
    es = OpenES(sigma=0.1, population_size=4, learning_rate=0.05, update="fromage", shaping="none")
    fused = optimizers.run_fused(es, tilted, 1, seeds=[0])[0]
    stepped = optimizers.run(es, tilted, 1, seed=0)
    for record in (fused, stepped):
        assert record.optimizer["layers"] == [3, 2]
        start, end = np.asarray(tilted.start), record.final_mean
        for a, b in ((0, 3), (3, 5)):  # each layer moved by lr / sqrt(1 + lr^2) of its norm (and shrank)
            moved = end[a:b] * np.sqrt(1 + 0.05**2) - start[a:b]
            np.testing.assert_allclose(np.linalg.norm(moved) / np.linalg.norm(start[a:b]), 0.05, rtol=1e-9)
    np.testing.assert_allclose(fused.final_mean, stepped.final_mean, rtol=1e-12)
    assert OpenES(update="adam").config()["layers"] is None  # one layer: the rule's own default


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
