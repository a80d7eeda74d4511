"""Robot dynamics for the closed-loop simulator: one pluggable motion backend.

A backend is a ``Dynamics`` (a NamedTuple of pure functions: hashable, passed to the
simulator as a static argument):

* ``init(sim, cell, world) -> state``: a robot resting on a free cell;
* ``step(sim, state, target_cell, world, speed, static) -> (state, short)``: advance
  ``static.dt`` seconds towards ``target_cell`` at up to ``speed`` m/s (``speed = 0``:
  stand still); ``short``: a loop bound of ``static`` was too small;
* ``position(state, world) -> [2]``: continuous position in cells (row, col);
* ``cell(state, world) -> [2]``: the grid cell the robot is on (for the planner);
* ``odometer(state) -> []``: metres travelled so far;
* ``distance_to(state, cell, world) -> []``: geodesic metres to a cell.

``sim`` is the ``settings.SimParams`` pytree (dynamic: a backend reads its own
settings there) and ``static`` the ``settings.SimStatic`` (loop bounds). A backend's
``settings`` names the ``settings.SETTINGS`` keys it reads (recorded with every
evaluation; a sweep can tell which keys matter to it).

``KINEMATIC`` (the default) moves along the SPEC 2 shortest grid path at exactly
``speed`` (``motion.advance``): it stops and turns instantly. ``mjx``
(``sim.mjx_dynamics``) is a simulated mobile base stepped by MuJoCo MJX, with
acceleration, speed and yaw-rate limits, tracking the same path.

``BACKENDS`` maps names (``--dynamics``) to backends. It is lazy: an entry may be
registered as a loader (``register(name, loader=...)``), called the first time the
entry is looked up (``BACKENDS[name]``, ``lookup``), so that listing the names or
importing jaxplace never imports what a backend needs (``mjx`` needs ``mujoco``).
A loaded backend is kept, so every look-up returns the same (hashable) object and
the simulator compiles once for it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import NamedTuple

from jaxtyping import Array, Float, Int

from jaxplace.sim import motion
from jaxplace.sim.world import EnvWorld


class Dynamics(NamedTuple):
    """A robot dynamics backend (see the module doc)."""

    init: Callable
    step: Callable
    position: Callable
    cell: Callable
    odometer: Callable
    distance_to: Callable
    name: str = "dynamics"
    settings: tuple[str, ...] = ()  # the ``settings.SETTINGS`` keys it reads (for records and sweeps)


def kinematic_step(
    sim, state: motion.EdgeState, target_cell: Int[Array, "2"], world: EnvWorld, speed: Float[Array, ""], static
):
    """Move ``speed * dt`` metres along the shortest grid path towards the target."""
    new, _, short = motion.advance(state, target_cell, world, speed * static.dt, static.robot_moves)
    return new, short


KINEMATIC = Dynamics(
    init=lambda sim, cell, world: motion.rest_at(cell),
    step=kinematic_step,
    position=lambda state, world: motion.edge_position(state),
    cell=lambda state, world: motion.nearest_cell(state),
    odometer=lambda state: state.odometer,
    distance_to=motion.distance_to,
    name="kinematic",
    settings=("robot_speed",),
)


def load_mjx() -> Dynamics:
    """The ``mjx`` backend (imports ``mujoco`` and ``mujoco.mjx``)."""
    from jaxplace.sim import mjx_dynamics as m

    m.compiled()  # build the MuJoCo model now, not while tracing
    return Dynamics(
        init=m.init,
        step=m.step,
        position=m.position,
        cell=m.cell,
        odometer=m.odometer,
        distance_to=m.distance_to,
        name="mjx",
        settings=m.SETTINGS,
    )


class Registry(Mapping):
    """Backends by name, each a ``Dynamics`` or a loader returning one (module doc)."""

    def __init__(self, backends: dict[str, Dynamics], loaders: dict[str, Callable[[], Dynamics]]):
        self._loaded = dict(backends)
        self._loaders = dict(loaders)

    def register(self, name: str, backend: Dynamics | None = None, *, loader: Callable[[], Dynamics] | None = None):
        """Add a backend, or a loader that builds it on first look-up."""
        if (backend is None) == (loader is None):
            raise ValueError("register: give a backend or a loader")
        self._loaded.pop(name, None)
        self._loaders.pop(name, None)
        if backend is not None:
            self._loaded[name] = backend
        else:
            self._loaders[name] = loader

    def __getitem__(self, name: str) -> Dynamics:
        if name not in self._loaded:
            if name not in self._loaders:
                raise KeyError(name)
            self._loaded[name] = self._loaders.pop(name)()
        return self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        return iter([*self._loaded, *(k for k in self._loaders if k not in self._loaded)])

    def __len__(self) -> int:
        return len(set(self._loaded) | set(self._loaders))

    def __contains__(self, name) -> bool:
        return name in self._loaded or name in self._loaders


#: Backends by name (``--dynamics``); ``mjx`` is loaded on first look-up.
BACKENDS: Registry = Registry({"kinematic": KINEMATIC}, {"mjx": load_mjx})


def lookup(name: str) -> Dynamics:
    """The backend called ``name`` (``KeyError`` naming the known ones otherwise)."""
    if name not in BACKENDS:
        raise KeyError(f"unknown dynamics {name!r} (known: {', '.join(BACKENDS)})")
    return BACKENDS[name]


def register(name: str, backend: Dynamics | None = None, *, loader: Callable[[], Dynamics] | None = None) -> None:
    """Add a backend to ``BACKENDS`` (or a loader that builds it when first asked for)."""
    BACKENDS.register(name, backend, loader=loader)


__all__ = ["BACKENDS", "KINEMATIC", "Dynamics", "Registry", "kinematic_step", "load_mjx", "lookup", "register"]
