import os
import shutil
import tempfile

import jax
import pytest

# The CLI keeps compiled programs on disk, as users get it. The tests must not fill the user's
# cache, but they share one of their own, for this session only: the many `sigmascope`
# subprocesses would otherwise compile the same programs cold, again and again. (The test of
# the cache itself gives it a folder of its own; the core-install tests keep theirs off.)
# pytest-xdist's workers inherit the variable from the process that made the folder, so all of
# a run's workers share it too, and only that process removes it.
SESSION_VARIABLE = "SIGMASCOPE_TEST_SESSION_CACHE"
OWN_CACHE = SESSION_VARIABLE not in os.environ
SESSION_CACHE = os.environ.setdefault(SESSION_VARIABLE, tempfile.mkdtemp(prefix="sigmascope-test-cache-"))
os.environ["SIGMASCOPE_CACHE_DIR"] = SESSION_CACHE

# Modules whose module-scoped fixtures are dear (a local Ray, a report, a viewer, a core
# install's runs) run whole on one worker under `--dist loadgroup`; every other test goes to
# whichever worker is free.
ONE_WORKER = ("test_ray_backend", "test_report", "test_viewer", "test_core_install", "test_rerun", "test_records")
# Modules that share a session fixture with one of those run on its worker, so that the fixture
# is made once: the lehman2018 runs (`lehman_results`) of test_lehman2018 and test_report.
WITH = {"test_lehman2018": "test_report"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.module.__name__.rsplit(".", 1)[-1] if item.module is not None else ""
        module = WITH.get(module, module)
        if module in ONE_WORKER:
            item.add_marker(pytest.mark.xdist_group(module))


def pytest_sessionfinish(session, exitstatus):
    if OWN_CACHE:
        shutil.rmtree(SESSION_CACHE, ignore_errors=True)

# Finite differences at epsilon 1e-7 need float64, as the CLI enables it.
jax.config.update("jax_enable_x64", True)
# The tests in this process use the session's cache too, from the start, as the CLI would: the
# same program is compiled by many tests (a landscape rebuilt by each test is a new Python
# function to JAX's in-memory cache, but the same program to the one on disk), and by both
# workers. (Before, a worker's cache came on with its first in-process `cli.main`.)
jax.config.update("jax_compilation_cache_dir", SESSION_CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


@pytest.fixture(scope="session")
def lehman_results():
    """The lehman2018 recipe's runs with its own settings, for seeds 0-4 (two compiled calls)."""
    from sigmascope.recipes import lehman2018

    return lehman2018.run_all(seeds=range(5))
