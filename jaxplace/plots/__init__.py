"""Figures (matplotlib, imported only inside the functions): ``plan`` (an
environment, one plan as in the paper's Fig. 3) and ``simulation`` (Fig. 2, Fig. 4,
an animation of one trajectory)."""

from jaxplace.plots.plan import path_length_m, plot_environment, plot_plan, reachable_objects, significant_mask

__all__ = ["path_length_m", "plot_environment", "plot_plan", "reachable_objects", "significant_mask"]
