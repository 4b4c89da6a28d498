"""Robustness: how good is the neighbourhood of a solution (Lehman et al. 2018, section 4).

Perturbation studies, scores and method comparisons land here (see the robustness issue);
the package sits above ``optimizers`` and below ``viewer`` in the layers of DESIGN.md.
"""
