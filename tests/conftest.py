import os

import jax
import pytest

# The CLI keeps compiled programs on disk; tests must not fill the user's cache (the one test
# of the cache gives it a folder of its own).
os.environ["SIGMASCOPE_CACHE_DIR"] = ""

# Finite differences at epsilon 1e-7 need float64, as the CLI enables it.
jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="session")
def lehman_results():
    """The lehman2018 recipe's runs with its own settings, for seeds 0-4 (two compiled calls)."""
    from sigmascope.recipes import lehman2018

    return lehman2018.run_all(seeds=range(5))
