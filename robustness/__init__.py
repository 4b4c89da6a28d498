"""Robustness: how good is the neighbourhood of a solution (Lehman et al. 2018, section 4).

    >>> from sigmascope import landscapes, robustness
    >>> study = robustness.perturbation_study(landscapes.get("donut"), [0.3, 0.0], sigma=0.05)
    >>> robustness.score(study).score

The whole study of run records, as ``sigmascope robustness`` and ``sigmascope report`` make it
(the same defaults and, bit for bit, the same numbers; ``api``):

    >>> result = robustness.study(records, sigma=0.05)   # records, paths or folders of them
    >>> robustness.report(records, "report.html")        # the HTML report and its JSON

``perturb`` draws and evaluates perturbations, ``scores`` turns a study into Lehman's score and
its relatives, ``expected`` estimates a run's expected fitness afresh (Figure 3), ``stats``
compares methods across runs (Figure 8), and ``report`` writes the self-contained HTML report
(the module is callable: ``report(records, out)``; ``report.build`` and ``report.write`` are its
parts). The package sits above ``optimizers`` and below ``viewer`` in the layers of docs/design.md.
"""

from sigmascope.robustness import report
from sigmascope.robustness.api import Study, Written, point, records_of, study
from sigmascope.robustness.expected import expected_fitness_along
from sigmascope.robustness.perturb import (
    PerturbationStudy,
    PrecisionWarning,
    RobustnessError,
    perturbation_studies,
    perturbation_study,
    sigma_sweep,
)
from sigmascope.robustness.report import ReportError
from sigmascope.robustness.scores import Robustness, robustness_score, score
from sigmascope.robustness.stats import compare

__all__ = [
    "PerturbationStudy",
    "PrecisionWarning",
    "ReportError",
    "Robustness",
    "RobustnessError",
    "Study",
    "Written",
    "compare",
    "expected_fitness_along",
    "perturbation_studies",
    "perturbation_study",
    "point",
    "records_of",
    "report",
    "robustness_score",
    "score",
    "sigma_sweep",
    "study",
]
