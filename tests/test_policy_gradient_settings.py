"""TRPO's and PPO's settings are checked by their declared types when a method is made: a
crafted run.json or a typo is one clear error, not a failure deep in an update."""

import pytest

from sigmascope.optimizers import PPO, TRPO, OptimizerError


@pytest.mark.parametrize("method, settings, message", [
    (TRPO, {"max_kl": 0}, "max_kl must be a finite number > 0, got 0"),
    (TRPO, {"max_kl": float("nan")}, "max_kl must be a finite number > 0"),
    (TRPO, {"cg_iters": 2.5}, "cg_iters must be an integer >= 1, got 2.5"),
    (TRPO, {"timesteps_per_batch": True}, "timesteps_per_batch must be an integer >= 1, got True"),
    (TRPO, {"entcoeff": -0.1}, "entcoeff must be a finite number >= 0"),
    (PPO, {"lam": 0.0}, r"lam must be a finite number in \(0, 1\]"),
    (PPO, {"lr": "fast"}, "lr must be a number, got 'fast'"),
    (PPO, {"clip_value": 1}, "clip_value must be True or False, got 1"),
    (PPO, {"hidden_sizes": (64, 0)}, "hidden_sizes must be a tuple of positive widths"),
    (PPO, {"environments": 0}, "environments must be an integer >= 1"),
])
def test_a_setting_that_cannot_work_is_refused_by_its_type(method, settings, message):
    with pytest.raises(OptimizerError, match=message):
        method(**settings)


def test_what_may_be_none_zero_or_an_int_for_a_float_is_taken():
    assert PPO(max_grad_norm=None).max_grad_norm is None  # no clipping
    assert TRPO(entcoeff=0.0, max_kl=1).max_kl == 1  # an int where a float is declared
