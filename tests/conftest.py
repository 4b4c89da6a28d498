import os
import shutil
import tempfile

import jax
import pytest

# The CLI keeps compiled programs on disk, as users get it. The tests must not fill the user's
# cache, but they share one of their own, for this session only: the many `sigmascope`
# subprocesses would otherwise compile the same programs cold, again and again. (The test of
# the cache itself gives it a folder of its own; the core-install tests keep theirs off.)
SESSION_CACHE = tempfile.mkdtemp(prefix="sigmascope-test-cache-")
os.environ["SIGMASCOPE_CACHE_DIR"] = SESSION_CACHE


def pytest_sessionfinish(session, exitstatus):
    shutil.rmtree(SESSION_CACHE, ignore_errors=True)

# Finite differences at epsilon 1e-7 need float64, as the CLI enables it.
jax.config.update("jax_enable_x64", True)


@pytest.fixture(scope="session")
def lehman_results():
    """The lehman2018 recipe's runs with its own settings, for seeds 0-4 (two compiled calls)."""
    from sigmascope.recipes import lehman2018

    return lehman2018.run_all(seeds=range(5))
