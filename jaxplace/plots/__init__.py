"""Figures (matplotlib, imported only inside the functions): ``plan`` (an
environment, one plan as in the paper's Fig. 3), ``simulation`` (Fig. 2, Fig. 4,
an animation of one trajectory), ``sweep`` (each metric against each swept setting),
``tuning`` (loss curves, the surrogate against the exact metric), ``next_object``
(next-object transition matrices side by side) and ``floorplan`` (the check-by-eye
overlay of a floor-plan conversion)."""

from jaxplace.plots.plan import path_length_m, plot_environment, plot_plan, reachable_objects, significant_mask

__all__ = ["path_length_m", "plot_environment", "plot_plan", "reachable_objects", "significant_mask"]
