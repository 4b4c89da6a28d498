"""Landscape arguments: one declared table per kind (landscapes.arguments) that checks them,
lists them (sigmascope list gym:) and is docs/extending.md's table; and flatten_policy, a policy
trained elsewhere as the flat vector of --theta, checked against a numpy forward pass."""

import inspect
import re
from pathlib import Path

import numpy as np
import pytest

from sigmascope import cli, landscapes
from sigmascope.landscapes import arguments
from tests.cli_checks import one_line_exit_2
from tests.needed_tools import require_module

DOC = Path(__file__).resolve().parent.parent / "docs" / "extending.md"



def run_with(spec, args):
    return ["run", "--landscape", spec, "--landscape-args", args, "--optimizer", "es", "--iterations", "1",
            "--out", "never-written"]


KINDS = [("gym:CartPole-v1", "gym"), ("jax:CartPole-v1", "jax")]


@pytest.mark.parametrize("spec, extra", KINDS)
def test_an_unknown_name_is_one_line_listing_every_accepted_one(capsys, tmp_path, monkeypatch, spec, extra):
    if extra == "gym":
        require_module("gymnasium", "gym")
    monkeypatch.chdir(tmp_path)
    line = one_line_exit_2(capsys, run_with(spec, '{"bogus": 1}'))
    accepted = sorted(a.name for a in arguments.declared(spec))
    assert f"takes no argument 'bogus'; it takes {', '.join(accepted)}" in line
    assert "from_function" not in line and not (tmp_path / "never-written").exists()


@pytest.mark.parametrize("spec, extra", KINDS)
@pytest.mark.parametrize("args, name, expected", [
    ('{"hidden": 16}', "hidden", "a list of at most 8 widths in [1, 4096] (e.g. [16]"),
    ('{"episodes": "3"}', "episodes", "an integer in [1, 10000]"),
    ('{"episodes": true}', "episodes", "an integer in [1, 10000]"),
    ('{"squash": 1}', "squash", "true or false"),
    ('{"episode_steps": 0}', "episode_steps", "an integer in [1, 1000000] or null"),
])
def test_a_value_of_the_wrong_type_names_the_argument_and_what_it_must_be(capsys, spec, extra, args, name,
                                                                         expected):
    if extra == "gym":
        require_module("gymnasium", "gym")
    line = one_line_exit_2(capsys, run_with(spec, args))
    assert f"{spec!r}: {name} must be {expected}" in line and "from_function" not in line, line


def test_each_kinds_own_arguments_are_refused_by_the_other(capsys):
    assert "takes no argument 'scale_observations'" in one_line_exit_2(
        capsys, run_with("gym:CartPole-v1", '{"scale_observations": true}'))
    assert "takes no argument 'threads'" in one_line_exit_2(capsys, run_with("jax:CartPole-v1", '{"threads": 2}'))


def test_a_built_in_and_a_module_attribute_name_what_they_take(capsys, tmp_path, monkeypatch):
    assert "takes no arguments" in one_line_exit_2(capsys, run_with("donut", '{"hidden": [4]}'))
    (tmp_path / "argtask.py").write_text(
        "from sigmascope import landscapes\n"
        "def make(dimension=2, scale=1.0):\n"
        "    return landscapes.from_function(lambda x: -(x ** 2).sum(-1), dimension=dimension)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    line = one_line_exit_2(capsys, run_with("argtask:make", '{"bogus": 1}'))
    assert line.endswith("'argtask:make' takes no argument 'bogus'; it takes dimension, scale")
    assert "from_function" not in line


MAKERS = {"gym:": "gym_env", "jax:": "jax_control", "gymnax:": "gymnax_env"}


def test_every_kind_has_its_make_function():
    assert set(arguments.KINDS) == set(MAKERS)


@pytest.mark.parametrize("kind, module", list(MAKERS.items()))
def test_the_table_is_the_make_functions_signature(kind, module):
    """Names and defaults declared are the ones make() has: the table cannot drift from the code."""
    import importlib

    parameters = dict(inspect.signature(importlib.import_module(f"sigmascope.landscapes.{module}").make).parameters)
    parameters.pop("env_id")
    declared = {a.name: a.default for a in arguments.KINDS[kind][0]}
    assert set(declared) == set(parameters)
    for name, default in declared.items():
        made = parameters[name].default
        assert (list(made) if isinstance(made, tuple) else made) == default, name


@pytest.mark.parametrize("kind", list(arguments.KINDS))
def test_list_prints_each_argument_and_the_docs_show_the_declared_table(capsys, kind):
    assert cli.main(["list", kind]) == 0
    out = capsys.readouterr().out
    for argument in arguments.KINDS[kind][0]:
        assert re.search(rf"^  {argument.name} +{re.escape(argument.type)} +default ", out, re.M), argument.name
    assert arguments.markdown(kind) in DOC.read_text(), f"docs/extending.md lacks the table of {kind}"


def test_list_of_a_built_in_says_it_takes_none(capsys):
    assert cli.main(["list", "donut"]) == 0
    assert "takes no arguments" in capsys.readouterr().out
    assert one_line_exit_2(capsys, ["list", "no-such-landscape"]).startswith("sigmascope: error: unknown landscape")


# -- flatten_policy ---------------------------------------------------------------------------------


def forward(pairs, x):
    """An MLP as torch's nn.Sequential(Linear, Tanh, ..., Linear) computes it, W as (out, in),
    then tanh: the squash of a Box-action landscape."""
    for index, (w, b) in enumerate(pairs):
        x = w @ x + b
        if index < len(pairs) - 1:
            x = np.tanh(x)
    return np.tanh(x)


def torch_like(rng, sizes):
    return [(rng.normal(size=(out, fan_in)), rng.normal(size=out)) for fan_in, out in zip(sizes, sizes[1:])]


def test_a_flattened_policy_acts_as_the_numpy_forward_pass_on_gym_pendulum():
    require_module("gymnasium", "gym")
    pendulum = landscapes.get("gym:Pendulum-v1", {"hidden": [8, 8]})  # 3 -> 8 -> 8 -> 1, one square layer
    pairs = torch_like(np.random.default_rng(1), [3, 8, 8, 1])
    theta = landscapes.flatten_policy(pairs, pendulum)
    task, policy = pendulum.task.task, pendulum.task.policy  # the GymEpisodes: its action map
    observations = np.random.default_rng(2).uniform(-1, 1, size=(5, 3))
    ours = task.actions(policy.act(policy.unpack(np.repeat(theta[None], 5, axis=0)), observations))
    expected = [2.0 * forward(pairs, x) for x in observations]  # onto Pendulum's [-2, 2]
    np.testing.assert_allclose(np.asarray(ours, float).reshape(5, 1), np.reshape(expected, (5, 1)), rtol=1e-12)
    # The same weights as Flax kernels (in, out), and as a state_dict saved with numpy, flatten alike.
    kernels = [(w.T, b) for w, b in pairs]
    np.testing.assert_array_equal(landscapes.flatten_policy(kernels, pendulum), theta)
    np.testing.assert_array_equal(landscapes.flatten_policy(kernels), theta)


def test_a_state_dict_saved_with_numpy_flattens_in_key_order(tmp_path):
    import jax.numpy as jnp

    cartpole = landscapes.get("jax:CartPole-v1", {"hidden": [6]})
    pairs = torch_like(np.random.default_rng(3), [4, 6, 2])
    np.savez(tmp_path / "policy.npz", **{"0.weight": pairs[0][0], "0.bias": pairs[0][1],
                                         "2.weight": pairs[1][0], "2.bias": pairs[1][1]})
    theta = landscapes.flatten_policy(np.load(tmp_path / "policy.npz"), cartpole)
    policy = cartpole.task.policy
    for x in np.random.default_rng(4).normal(size=(4, 4)):
        hidden = np.tanh(pairs[0][0] @ x + pairs[0][1])
        expected = pairs[1][0] @ hidden + pairs[1][1]  # logits: Discrete actions take their argmax
        np.testing.assert_allclose(np.asarray(policy.act_jax(jnp.asarray(theta), jnp.asarray(x))), expected,
                                   rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("layers, like, message", [
    ([(np.ones((8, 4)), np.ones(8)), (np.ones((2, 7)), np.ones(2))], (4, 8, 2), "layer 1: W is \\(2, 7\\)"),
    ([(np.ones((8, 4)), np.ones(8))], (4, 8, 2), "has 2 layer\\(s\\)"),
    ([(np.ones((8, 4)), np.ones(8)), (np.ones((2, 8)), np.ones(3))], None, "layer 1: W is \\(2, 8\\)"),
    ({"0.weight": np.ones((8, 4)), "0.bias": np.ones(8), "2.weight": np.ones((2, 9)), "2.bias": np.ones(2)},
     (4, 8, 2), "layer 1 \\(2.weight\\)"),
    ({"0.weight": np.ones((8, 4))}, None, "has no 0.bias"),
    ({"0.weight": np.ones((8, 4)), "0.bias": np.ones(8), "1.running_mean": np.ones(8)}, None, "'1.running_mean'"),
    ([(np.ones((4, 4)), np.ones(4))], None, "every W is square"),
    ([(np.full((2, 3), np.nan), np.ones(2))], None, "non-finite"),
])
def test_weights_that_do_not_fit_name_the_first_mismatch(layers, like, message):
    with pytest.raises(landscapes.LandscapeError, match=message):
        landscapes.flatten_policy(layers, like)


def test_square_weights_flatten_once_their_orientation_is_given():
    w, b = np.arange(4.0).reshape(2, 2), np.array([5.0, 6.0])
    np.testing.assert_array_equal(landscapes.flatten_policy([(w, b)], weights="out_in"), [0, 1, 2, 3, 5, 6])
    np.testing.assert_array_equal(landscapes.flatten_policy([(w, b)], weights="in_out"), [0, 2, 1, 3, 5, 6])
