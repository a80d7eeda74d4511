"""The tuned parameters and their unconstrained coordinates (``encode`` / ``decode``),
their defaults, the random-search box, and a ``Protocol`` or world with a setting of them.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from jaxplace.base import settings as declared
from jaxplace.base.settings import SETTINGS
from jaxplace.core.params import Params
from jaxplace.sim.settings import Protocol
from jaxplace.sim.world import with_eps_d as world_with_eps_d

#: The tuned parameters, by the key of a scenario file's ``params``, and how each is
#: kept in its range: "exp" (> 0), "softplus" (>= 0), "angle" ((0, pi)); declared in
#: ``base.settings`` (a setting's ``tuned``).
TUNED: dict[str, str] = declared.TUNED


def default_values(resolution: float = 0.25) -> dict[str, float]:
    """SPEC's values of the tuned parameters (``eps_d``: one cell)."""
    return {k: float(resolution) if SETTINGS[k].default is None else float(SETTINGS[k].default) for k in TUNED}


def _softplus_inv(x: float) -> float:
    return x + math.log(-math.expm1(-x)) if x < 20 else x


def encode(values: dict[str, float]) -> dict[str, Array]:
    """Unconstrained coordinates ``z`` of a setting (the inverse of ``decode``)."""
    out = {}
    for k, how in TUNED.items():
        v = float(values[k])
        if how == "exp":
            z = math.log(v)
        elif how == "softplus":
            z = _softplus_inv(max(v, 1e-6))
        else:
            q = min(max(v / math.pi, 1e-6), 1 - 1e-6)
            z = math.log(q / (1 - q))
        out[k] = jnp.asarray(z, jnp.float32)
    return out


def decode(z: dict[str, Array]) -> dict[str, Array]:
    """A setting from unconstrained coordinates: every value in its valid range."""
    out = {}
    for k, how in TUNED.items():
        if how == "exp":
            out[k] = jnp.exp(z[k])
        elif how == "softplus":
            out[k] = jax.nn.softplus(z[k])
        else:
            out[k] = jnp.pi * jax.nn.sigmoid(z[k])
    return out


def host_values(values: dict) -> dict[str, float]:
    """A setting as plain floats (JSON)."""
    return {k: float(np.asarray(values[k])) for k in TUNED}


#: The box random search draws from (``random_values``): (low, high, "lin" or "log"),
#: declared in ``base.settings`` (a setting's ``tuned.box``).
RANDOM_BOX: dict[str, tuple[float, float, str]] = {k: SETTINGS[k].tuned.box for k in TUNED}


def random_values(rng: np.random.Generator) -> dict[str, float]:
    """A random setting from ``RANDOM_BOX`` (uniform, or log-uniform for scales)."""
    out = {}
    for k, (lo, hi, how) in RANDOM_BOX.items():
        out[k] = (
            float(rng.uniform(lo, hi)) if how == "lin" else float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
        )
    return out


def random_population(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    """``n`` random settings from ``RANDOM_BOX`` at once, ``[n]`` float64 per key (the
    distribution of ``random_values``)."""
    out = {}
    for k, (lo, hi, how) in RANDOM_BOX.items():
        out[k] = rng.uniform(lo, hi, n) if how == "lin" else np.exp(rng.uniform(math.log(lo), math.log(hi), n))
    return out


def encode_array(values: dict) -> dict[str, np.ndarray]:
    """``encode`` for arrays of settings (numpy, float32): the unconstrained
    coordinates a black-box search starts from or draws in."""
    out = {}
    for k, how in TUNED.items():
        v = np.asarray(values[k], np.float64)
        if how == "exp":
            z = np.log(v)
        elif how == "softplus":
            v = np.maximum(v, 1e-6)
            z = np.where(v < 20, v + np.log(-np.expm1(-np.minimum(v, 20.0))), v)
        else:
            q = np.clip(v / math.pi, 1e-6, 1 - 1e-6)
            z = np.log(q / (1 - q))
        out[k] = z.astype(np.float32)
    return out


def protocol_with(protocol: Protocol, values: dict) -> Protocol:
    """``protocol`` with a setting of the tuned parameters (host floats)."""
    v = host_values(values)
    planner = protocol.planner._replace(**{k: v[k] for k in TUNED if k in Params._fields})
    return protocol._replace(planner=planner, fields=protocol.fields._replace(eps_d=v["eps_d"]))


__all__ = [
    "RANDOM_BOX",
    "TUNED",
    "decode",
    "default_values",
    "encode",
    "encode_array",
    "host_values",
    "protocol_with",
    "random_population",
    "random_values",
    "world_with_eps_d",
]
