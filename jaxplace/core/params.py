"""Planner parameters (SPEC defaults).

Kept apart as in gymnax/jumanji:

* ``Params``: a pytree of float scalars read by the planner core (likelihood,
  observation handling, the significance rule of ``w(n)``). Pass it as an argument: it can be vmapped over and
  differentiated (``jax.grad`` with respect to ``eps_a``, ``alpha_t``, ...).
* ``Temperatures``: the relaxed planner's temperatures (SPEC 12; ``None`` = exact).
* ``FieldConfig``: what shapes the cached per-map fields (heading lookahead, snap
  radius, ``eps_d``). Changing it means recomputing the fields with ``prepare``.

``n_max`` (the belief horizon) sets array shapes and is a static argument.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

N_MAX = 4  # SPEC 7 default horizon
#: Longest horizon accepted from input files and settings (``n_max`` sets array shapes).
MAX_N_MAX = 64


class Params(NamedTuple):
    """Dynamic planner parameters; each leaf a float32 scalar (or [B] when batched)."""

    eps_a: float = 0.1  # rad, angle regulariser in Eq. 9
    eps_t: float = 0.1  # s, time regulariser in Eq. 9
    alpha_a: float = 1.0  # exponent on the angle term
    alpha_t: float = 1.0  # exponent on the time term
    away_angle: float = math.pi / 2  # rad, "moving away" threshold (SPEC 6)
    f_update: float = 2.0  # Hz, observation rate
    min_speed: float = 0.2  # m/s, speed floor (SPEC 5)
    sig_k: float = 1.0  # significance threshold of w(n): bel > mu + sig_k * sigma (SPEC 8: 1)

    def as_arrays(self) -> Params:
        return Params(*(jnp.asarray(x, jnp.float32) for x in self))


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


class FieldConfig(NamedTuple):
    """Settings baked into the cached fields of a map (host-side floats)."""

    lookahead: float = 1.0  # m, theta_opt lookahead (0 = one step, as in the paper)
    snap_radius: float = 1.0  # m, how far a position off the free space is snapped
    eps_d: float | None = None  # m, utility regulariser; None = one cell (the resolution)


PARAM_NAMES = Params._fields
FIELD_NAMES = FieldConfig._fields

#: Accepted range of every ``Params`` and ``FieldConfig`` value read from an input file
#: or a flag: ``(low, low_open, high)``, both ends in the value's unit, ``high``
#: inclusive. Lower ends keep float32 away from its subnormals (which CPUs flush to 0:
#: an ``eps`` of 1e-45 would put a pole back into Eq. 9), upper ends keep every term of
#: the likelihood and the utility inside float32. ``lookahead`` and ``snap_radius``
#: are further bounded by the diagonal of the map they are used on (``formats``).
RANGES: dict[str, tuple[float, bool, float]] = {
    "eps_a": (1e-6, False, 1e3),  # rad
    "eps_t": (1e-6, False, 1e6),  # s
    "alpha_a": (0.0, False, 1e3),
    "alpha_t": (0.0, False, 1e3),
    "away_angle": (0.0, False, math.pi),  # rad
    "f_update": (1e-3, False, 1e3),  # Hz
    "min_speed": (1e-3, False, 100.0),  # m/s
    "sig_k": (0.0, False, 1e3),
    "lookahead": (0.0, False, 1e6),  # m (and at most the map's diagonal)
    "snap_radius": (0.0, False, 1e6),  # m (and at most the map's diagonal)
    "eps_d": (1e-6, False, 1e6),  # m
}
