import jax
import pytest

# Finite differences at epsilon 1e-7 need float64, as the CLI enables it.
jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="session")
def lehman_results():
    """The lehman2018 recipe's runs with its own settings, for seeds 0-4 (two compiled calls)."""
    from sigmascope.recipes import lehman2018

    return lehman2018.run_all(seeds=range(5))
