"""The Python API of the robustness studies without JAX's x64 mode: its numbers are float32's,
not the command line's (which turns x64 on), and it says so (``robustness.PrecisionWarning``)."""

import subprocess
import sys

SCRIPT = """
import warnings
import jax
jax.config.update("jax_enable_x64", {x64})
from sigmascope import landscapes, robustness
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    robustness.perturbation_study(landscapes.get("donut"), [0.3, 0.0], sigma=0.05, perturbations=10)
    robustness.study([robustness.point(landscapes.get("donut"), [0.3, 0.0])], sigma=0.05, perturbations=10)
print(sorted({{(w.filename, w.lineno) for w in caught if type(w.message).__name__ == "PrecisionWarning"}}))
print(sorted({{type(w.message).__name__ for w in caught}}))
"""


def _warnings(x64: bool) -> str:
    done = subprocess.run([sys.executable, "-c", SCRIPT.format(x64=x64)], capture_output=True, text=True,
                          timeout=300, stdin=subprocess.DEVNULL, check=False)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-2:]


def test_without_x64_a_study_warns_that_its_numbers_are_not_the_command_lines():
    places, kinds = _warnings(False)
    assert "PrecisionWarning" in kinds
    # The warning names the caller's lines (the two calls, lines 8 and 9 of the script), not
    # sigmascope's own module, so that a notebook shows the cell that asked.
    assert places == "[('<string>', 8), ('<string>', 9)]"
    assert "PrecisionWarning" not in _warnings(True)[1]
