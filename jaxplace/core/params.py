"""The planner's parameters, as pytrees (their keys, defaults and ranges: ``base.settings``).

Kept apart as in gymnax/jumanji:

* ``Params``: a pytree of float scalars read by the planner core (likelihood,
  observation handling, the significance rule of ``w(n)``). Pass it as an argument:
  it can be vmapped over and differentiated (``jax.grad`` with respect to ``eps_a``,
  ``alpha_t``, ...).
* ``Temperatures``: the relaxed planner's temperatures (SPEC 12; ``None`` = exact).
* ``FieldConfig``: what shapes the cached per-map fields (heading lookahead, snap
  radius, ``eps_d``). Changing it means recomputing the fields with ``prepare``.

``n_max`` (the belief horizon) sets array shapes and is a static argument.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from jaxplace.base import settings
from jaxplace.base.settings import MAX_N_MAX, N_MAX


class Params(settings.group_tuple("Params", "planner")):
    """Dynamic planner parameters; each leaf a float32 scalar (or [B] when batched)."""

    __slots__ = ()

    def as_arrays(self) -> Params:
        return Params(*(jnp.asarray(x, jnp.float32) for x in self))


class FieldConfig(settings.group_tuple("FieldConfig", "fields")):
    """Settings baked into the cached fields of a map (host-side floats)."""

    __slots__ = ()


Params.__doc__ += "\n\n" + settings.describe("planner")
FieldConfig.__doc__ += "\n\n" + settings.describe("fields")


class Temperatures(NamedTuple):
    """Temperatures of the relaxed planner (SPEC 12), dynamic float leaves.

    Passing a ``Temperatures`` instead of ``None`` to the functions that take one is
    the static switch between the exact model (``None``, the default everywhere) and
    the relaxed one: the two are different programs. Each relaxation tends to its
    exact rule as its temperature goes to 0.
    """

    tau_w: float = 0.02  # significance in w(n): sigmoid((bel - threshold) / tau_w) (belief units)
    tau_u: float = 0.05  # target: softmax of log U / tau_u over the candidate cells
    tau_away: float = 0.1  # rad, moving away: sigmoid((da - away_angle) / tau_away)
    tau_v: float = 0.02  # m/s, speed floor: smooth max(speed, min_speed)

    def as_arrays(self) -> Temperatures:
        return Temperatures(*(jnp.asarray(x, jnp.float32) for x in self))


PARAM_NAMES = Params._fields
FIELD_NAMES = FieldConfig._fields

__all__ = ["FIELD_NAMES", "MAX_N_MAX", "N_MAX", "PARAM_NAMES", "FieldConfig", "Params", "Temperatures"]
