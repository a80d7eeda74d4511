"""Layer 1: the planner core (SPEC 2-9 and 12), pure JAX array programs.

``geodesic`` and ``raster`` (distance fields), ``interaction`` (the interaction model
and ``T``), ``params`` (the planner's parameters), ``belief`` (likelihood, belief,
``w(n)``), ``utility`` (utility map and target), ``candidates`` (exact candidate
pruning), ``planner`` (``prepare`` and ``plan``), ``relaxed`` (SPEC 12's
relaxations). ``jaxplace`` re-exports the public names.
"""
