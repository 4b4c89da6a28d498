"""A fused call reports its progress chunk by chunk of its steps, without changing its records;
``sigmascope run`` moves a bar with it, as it does for ask/tell runs."""

import jax.numpy as jnp
import numpy as np
import pytest

from sigmascope import cli, landscapes, optimizers
from sigmascope.optimizers.fused import PROGRESS_UPDATES


def sphere(x):
    return jnp.sum(x ** 2, axis=-1)


TASK = landscapes.from_function(sphere, dimension=3, start=[1.0, -0.5, 2.0], maximize=False)


@pytest.mark.parametrize("kept", [{}, {"population_every": 7, "mean_every": 4}])
def test_progress_comes_in_chunks_and_the_records_are_bit_identical(kept):
    """The chunks' last one runs past t = T (251 steps in chunks of 3): nothing kept may move."""
    es = optimizers.OpenES(sigma=0.1, population_size=8, learning_rate=0.05)
    iterations = 250
    calls = []
    watched = optimizers.run_fused(es, TASK, iterations, seeds=[0, 3], progress=lambda d, t: calls.append((d, t)),
                                   **kept)
    plain = optimizers.run_fused(es, TASK, iterations, seeds=[0, 3], **kept)
    done = [d for d, _ in calls]
    assert {t for _, t in calls} == {iterations} and max(done) == iterations
    every = 3  # ceil(251 / 100) steps a chunk
    assert sorted(set(done)) == list(range(every, iterations, every)) + [iterations]  # each chunk, then the end
    assert len(calls) <= PROGRESS_UPDATES + 2
    for a, b in zip(watched, plain):
        assert a.arrays.keys() == b.arrays.keys()
        for name in a.arrays:
            if name != "wall_time":
                assert np.array_equal(a.arrays[name], b.arrays[name]), name
        assert a.final_fitness == b.final_fitness


def test_the_run_command_moves_a_bar_during_a_fused_call(tmp_path, monkeypatch):
    from sigmascope.commands import run_progress

    seen = []
    original = run_progress.Reporter.fused

    def spying(self, seeds):
        context = original(self, seeds)

        class Spy:
            def __enter__(self):
                progress = context.__enter__()
                return lambda done, total: (seen.append(done), progress(done, total))

            def __exit__(self, *exc):
                return context.__exit__(*exc)

        return Spy()

    monkeypatch.setattr(run_progress.Reporter, "fused", spying)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sphere_task.py").write_text(
        "import jax.numpy as jnp\nfrom sigmascope import landscapes\n"
        "def make():\n"
        "    return landscapes.from_function(lambda x: -jnp.sum(x ** 2, -1), dimension=2, start=[1., 1.])\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert cli.main(["run", "--landscape", "sphere_task:make", "--optimizer", "es", "--sigma", "0.1",
                     "--learning-rate", "0.05", "--iterations", "40", "--seeds", "0-1", "--out", "runs"]) == 0
    assert seen and seen[-1] == 40 and len(set(seen)) > 10  # chunk by chunk, not once at the end
    assert len(list((tmp_path / "runs").glob("*.run.npz"))) == 2
