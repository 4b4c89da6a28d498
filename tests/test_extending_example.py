"""The optimizer of docs/extending.md's "Add an optimizer" works as written: its code block, run
as a module, is an optimizer the runners take, whose declarations give its swept Params and
checks, and which climbs the donut, its sigma adapting by the 1/5 success rule."""

import re
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from sigmascope import landscapes, optimizers
from sigmascope.optimizers import OptimizerError

DOC = Path(__file__).resolve().parent.parent / "docs" / "extending.md"


@pytest.fixture
def example(monkeypatch):
    """The page's ``one_plus_lambda.py`` block, executed as a module of its own."""
    blocks = re.findall(r"```python file=one_plus_lambda\.py\n(.*?)```", DOC.read_text(), re.S)
    assert len(blocks) == 1
    assert 30 <= blocks[0].count("\n") <= 60  # a whole optimizer, about 40 lines
    module = types.ModuleType("one_plus_lambda_example")
    monkeypatch.setitem(sys.modules, module.__name__, module)
    exec(compile(blocks[0], f"{DOC.name}: one_plus_lambda.py", "exec"), module.__dict__)
    return module


def test_the_declarations_make_its_swept_params_and_checks(example):
    cls = example.OnePlusLambda
    assert cls.swept == ("sigma",) and cls.Params._fields == ("sigma",)  # no update rule: none of its values
    assert cls().config()["learning_rate"] is None
    with pytest.raises(OptimizerError, match=r"adaptation must lie in \(1, 4\]"):
        cls(adaptation=1.0)
    with pytest.raises(OptimizerError, match="population_size must be an integer >= 2"):
        cls(population_size=1)
    with pytest.raises(OptimizerError, match="sigma must be a finite number > 0"):
        cls().init(np.zeros(2), 0, sigma=-0.1)


def test_it_climbs_the_donut_and_adapts_sigma(example):
    donut = landscapes.get("donut")
    optimizer = example.OnePlusLambda()
    record = optimizers.run(optimizer, donut, 100, seed=0)
    start = float(record.arrays["fitness"][0])
    assert record.final_fitness > start + 0.5, (start, record.final_fitness)
    sigma = np.asarray(record.arrays["sigma"])
    assert sigma[0] == pytest.approx(0.1) and sigma.max() > 0.15 and sigma[-1] < 0.02  # grows, then narrows in
    assert np.all(np.diff(record.arrays["evaluations"]) == 8)

    fused = optimizers.run_fused(optimizer, [donut] * 2, 100, seeds=[0, 1], sigma=[0.1, 0.2])
    np.testing.assert_allclose(fused[0].arrays["mean"], record.arrays["mean"], rtol=1e-9)
    alone = optimizers.run(optimizer, donut, 100, seed=1, sigma=0.2)
    np.testing.assert_allclose(fused[1].arrays["mean"], alone.arrays["mean"], rtol=1e-9)
    assert all(r.final_fitness > start + 0.5 for r in fused)
