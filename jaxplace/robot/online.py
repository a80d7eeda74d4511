"""The planner on a robot: built once per environment, updated from each observation.

``Planner`` keeps, between calls, everything that does not change (the map's fields
and candidate cells, the interaction model, the parameters) and what it has learnt
(the last object the person used, the recent samples of their track, the current
goal). Each ``update`` runs one compiled program (``online_step``), the same for
every call: nothing recompiles between observations.

One update, in order (``online_step``, one stage per line):

1. **observe**: the sample goes into a ring of the newest ``MAX_TRACK_SAMPLES``; a
   sample after the track was lost starts the ring afresh;
2. **smooth** (``smooth``): over the samples of the last ``track_window`` seconds,
   the position is a least-squares line fit in time evaluated at the newest sample
   (no lag for a person walking straight), the velocity is the mean of the
   tracker's velocities where it gives them, else the fit's slope; the speed is its
   norm. The heading comes from the velocity when the speed is at least
   ``heading_min_speed``, else from the circular mean of the track's orientations
   whose variance is finite, else it is the last heading (0, east, before any);
3. **plan**: the planner core (``core.planner.weigh`` and ``decide``, SPEC 5-9) on
   the smoothed observation, the last object and the robot's cell;
4. **goal** (``choose_goal``): the planner's target becomes the new goal only if
   there is no goal yet, or the current goal became invalid (blocked, or out of the
   robot's component), or the target's utility is at least ``1 + goal_margin``
   times the current goal's under the new belief; and never sooner than
   ``goal_interval`` seconds after the last goal (except for the first). While the
   track is lost (unseen for more than ``track_lost_after`` s), the goal holds;
5. **path**: the step-rule path (SPEC 2) from the robot's cell to the goal, along a
   step field computed once per goal.

A lost track: ``Update.status`` is ``"lost"``, the goal holds and no goal is sent;
belief and ``w`` are those of the last smoothed state. When the person is seen
again, the smoothing starts from the new sample (the last heading is kept as the
fallback). Before any sample, ``status`` is ``"no_track"`` and there is no goal.

Several tracks: ``update`` takes one sample or a list of them (one per tracked
person) and follows one person: the track ``person_id`` if the planner was given
one (no other track is ever followed), else the track it followed last while that
one is present, else the track nearest the last smoothed position, else the one
with the lowest id. Interaction events of other tracks are ignored.

Times: stamps are seconds (a ROS stamp's ``sec + nanosec * 1e-9``); the planner
counts from its first stamp in float64 on the host and passes float32 seconds since
then, so hours of stamps keep sub-millisecond resolution.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxplace.base import frame as frames
from jaxplace.base import grid, settings
from jaxplace.base.entry import entry_point
from jaxplace.base.grid import NEIGHBOURS
from jaxplace.core import geodesic
from jaxplace.core.candidates import Candidates, Pruning, prune
from jaxplace.core.params import N_MAX, FieldConfig, Params
from jaxplace.core.planner import (
    NOTHING_REACHABLE,
    PERSON_NOT_SNAPPED,
    ROBOT_NOT_SNAPPED,
    Fields,
    Model,
    Observation,
    Plan,
    Scene,
    decide,
    default_model,
    prepare,
    weigh,
)
from jaxplace.robot.track import Interaction, TrackSample

#: Track samples kept (the newest); the smoothing window uses those within ``track_window``.
MAX_TRACK_SAMPLES = 64


class OnlineSettings(settings.group_tuple("OnlineSettings", "online")):
    """Settings of the online planner (dynamic float32 leaves: changing one recompiles nothing)."""

    __slots__ = ()

    def as_arrays(self) -> OnlineSettings:
        return OnlineSettings(*(jnp.asarray(x, jnp.float32) for x in self))


OnlineSettings.__doc__ += "\n\n" + settings.describe("online")


class Known(NamedTuple):
    """What the planner knows of its environment and never changes between calls."""

    scene: Scene
    fields: Fields
    candidates: Candidates
    model: Model
    params: Params
    origin: Float[Array, "2"]  # map-frame (x, y) of the grid's lower-left corner, m


class Track(NamedTuple):
    """The newest samples of the followed track (a ring)."""

    stamp: Float[Array, " S"]  # s since the planner's epoch; -inf: empty slot
    xy: Float[Array, "S 2"]  # m, map frame
    v: Float[Array, "S 2"]  # m/s; NaN where the tracker gave none
    yaw: Float[Array, " S"]  # rad, map frame; NaN where none or of unknown variance
    next: Int[Array, ""]  # the slot the next sample goes into


class OnlineState(NamedTuple):
    """What the planner has learnt so far (a pytree: copy it to restore a state)."""

    track: Track
    last_seen: Float[Array, ""]  # stamp of the newest sample; -inf before any
    heading: Float[Array, ""]  # the last heading, index frame; NaN before any
    last_object: Int[Array, ""]  # the object last used; -1 unknown
    goal: Int[Array, "2"]  # the current goal cell; (-1, -1) none
    goal_since: Float[Array, ""]  # stamp the goal was set; -inf none
    goal_steps: Int[Array, "H W"]  # step towards the goal (NEIGHBOURS index); -1 at the goal, blocked, unreachable


class Inputs(NamedTuple):
    """One call's inputs as arrays."""

    now: Float[Array, ""]  # the call's stamp, s since the epoch
    has_sample: Bool[Array, ""]
    stamp: Float[Array, ""]  # the sample's stamp
    xy: Float[Array, "2"]  # m
    v: Float[Array, "2"]  # m/s; NaN none
    yaw: Float[Array, ""]  # rad; NaN none
    event: Int[Array, ""]  # object used at this call; -1 none
    robot_xy: Float[Array, "2"]  # m; NaN: no robot pose


class Person(NamedTuple):
    """The smoothed observation of the person."""

    xy: Float[Array, "2"]  # m, map frame
    theta: Float[Array, ""]  # heading, index frame
    speed: Float[Array, ""]  # m/s
    samples: Int[Array, ""]  # samples in the window


class Step(NamedTuple):
    """What one update computed."""

    plan: Plan  # the planner core's answer on the smoothed observation
    person: Person
    tracking: Bool[Array, ""]  # a sample was seen and the track is not lost
    goal: Int[Array, "2"]  # the goal after this update; (-1, -1) none
    new_goal: Bool[Array, ""]  # the goal changed at this update
    goal_utility: Float[Array, ""]  # U at the goal under this update's belief
    path: Int[Array, "L 2"]  # robot -> goal cells, padded with -1
    path_len: Int[Array, ""]  # steps in ``path``
    path_complete: Bool[Array, ""]  # the path reaches the goal
    last_object: Int[Array, ""]  # the object last used; -1 unknown
    utility: Float[Array, "H W"] | None  # the utility map when asked for


def empty_state(shape: tuple[int, int]) -> OnlineState:
    s = MAX_TRACK_SAMPLES
    track = Track(
        jnp.full((s,), -jnp.inf, jnp.float32),
        jnp.zeros((s, 2), jnp.float32),
        jnp.full((s, 2), jnp.nan, jnp.float32),
        jnp.full((s,), jnp.nan, jnp.float32),
        jnp.asarray(0, jnp.int32),
    )
    return OnlineState(
        track,
        jnp.asarray(-jnp.inf, jnp.float32),
        jnp.asarray(jnp.nan, jnp.float32),
        jnp.asarray(-1, jnp.int32),
        jnp.full((2,), -1, jnp.int32),
        jnp.asarray(-jnp.inf, jnp.float32),
        jnp.full(shape, -1, jnp.int32),
    )


# --------------------------------------------------------------------------- stages


def is_lost(state: OnlineState, now: Float[Array, ""], cfg: OnlineSettings) -> Bool[Array, ""]:
    """No sample yet, or none for more than ``track_lost_after`` seconds."""
    return ~jnp.isfinite(state.last_seen) | (now - state.last_seen > cfg.track_lost_after)


def observe(state: OnlineState, x: Inputs, cfg: OnlineSettings) -> OnlineState:
    """The sample into the ring (a fresh ring after a lost track) and the last object."""
    fresh = is_lost(state, x.stamp, cfg)
    t = state.track
    stamp = jnp.where(fresh, -jnp.inf, t.stamp)
    i = jnp.where(fresh, 0, t.next)
    put = x.has_sample
    track = Track(
        jnp.where(put, stamp.at[i].set(x.stamp), t.stamp),
        jnp.where(put, t.xy.at[i].set(x.xy), t.xy),
        jnp.where(put, t.v.at[i].set(x.v), t.v),
        jnp.where(put, t.yaw.at[i].set(x.yaw), t.yaw),
        jnp.where(put, (i + 1) % MAX_TRACK_SAMPLES, t.next).astype(jnp.int32),
    )
    return state._replace(
        track=track,
        last_seen=jnp.where(put, x.stamp, state.last_seen),
        last_object=jnp.where(x.event >= 0, x.event, state.last_object).astype(jnp.int32),
    )


def smooth(state: OnlineState, cfg: OnlineSettings) -> Person:
    """Position, heading and speed from the samples of the last ``track_window``
    seconds before the newest (module doc, stage 2)."""
    t = state.track
    m = jnp.isfinite(t.stamp) & (t.stamp > state.last_seen - cfg.track_window)
    n = jnp.sum(m.astype(jnp.int32))
    wm = m.astype(jnp.float32)
    count = jnp.maximum(jnp.sum(wm), 1.0)
    ts = jnp.where(m, t.stamp, 0.0)
    t_mean = jnp.sum(ts * wm) / count
    xy_mean = jnp.sum(t.xy * wm[:, None], axis=0) / count
    dt = jnp.where(m, ts - t_mean, 0.0)
    var = jnp.sum(dt * dt)
    fitted = var > 1e-9
    slope = jnp.where(fitted, jnp.sum(dt[:, None] * (t.xy - xy_mean[None]) * wm[:, None], axis=0) / jnp.where(fitted, var, 1.0), 0.0)
    xy = xy_mean + slope * (state.last_seen - t_mean)
    xy = jnp.where(jnp.isfinite(xy), xy, xy_mean)
    given = m & jnp.isfinite(t.v).all(axis=1)
    n_given = jnp.sum(given.astype(jnp.float32))
    v_given = jnp.sum(jnp.where(given[:, None], t.v, 0.0), axis=0) / jnp.maximum(n_given, 1.0)
    v = jnp.where(n_given > 0, v_given, slope)
    speed = jnp.sqrt(jnp.sum(v * v))
    has_yaw = m & jnp.isfinite(t.yaw)
    c = jnp.sum(jnp.where(has_yaw, jnp.cos(t.yaw), 0.0))
    s = jnp.sum(jnp.where(has_yaw, jnp.sin(t.yaw), 0.0))
    from_velocity = (speed >= cfg.heading_min_speed) & (speed > 0)
    from_yaw = has_yaw.any() & ((c != 0) | (s != 0))
    last = jnp.where(jnp.isfinite(state.heading), state.heading, 0.0)
    theta = jnp.where(
        from_velocity,
        frames.theta_of_yaw(jnp.arctan2(v[1], v[0])),
        jnp.where(from_yaw, frames.theta_of_yaw(jnp.arctan2(s, c)), last),
    )
    return Person(xy, theta.astype(jnp.float32), speed, n)


def cell_at(known: Known, xy: Float[Array, "2"]) -> Int[Array, "2"]:
    """The cell holding a map-frame point (``base.frame``); (-1, -1) for NaN."""
    h = known.scene.free.shape[0]
    f = frames.MapFrame(known.scene.resolution, h, known.origin[0], known.origin[1])
    row, col = frames.index_of(f, xy[0], xy[1])
    cell = jnp.stack([row, col])
    ok = jnp.isfinite(cell).all()
    return jnp.where(ok, jnp.clip(cell, -1, 1 << 20), -1).astype(jnp.int32)


def goal_utility(a: Float[Array, " K"], fields: Fields, goal: Int[Array, "2"]) -> Float[Array, ""]:
    """``U`` at ``goal`` (SPEC 9) for object weights ``a``; 0 without a goal."""
    h, w = fields.label.shape
    g = jnp.clip(goal, 0, jnp.array([h - 1, w - 1]))
    u = jnp.sum(a * fields.inv_dist[:, g[0], g[1]])
    return jnp.where(goal[0] >= 0, u, 0.0)


def choose_goal(
    state: OnlineState,
    known: Known,
    plan: Plan,
    u_goal: Float[Array, ""],
    robot: Int[Array, "2"],
    lost: Bool[Array, ""],
    now: Float[Array, ""],
    cfg: OnlineSettings,
) -> tuple[Int[Array, "2"], Bool[Array, ""]]:
    """The goal after this update and whether it changed (module doc, stage 4)."""
    goal = state.goal
    has_goal = goal[0] >= 0
    h, w = known.fields.label.shape
    g = jnp.clip(goal, 0, jnp.array([h - 1, w - 1]))
    label = known.fields.label
    goal_ok = has_goal & known.scene.free[g[0], g[1]] & (label[g[0], g[1]] == label[robot[0], robot[1]])
    rate_ok = ~has_goal | (now - state.goal_since >= cfg.goal_interval)
    better = plan.utility_max >= u_goal * (1.0 + cfg.goal_margin)
    other = jnp.any(plan.target != goal)
    change = ~lost & plan.valid & rate_ok & (~goal_ok | better) & other
    return jnp.where(change, plan.target, goal).astype(jnp.int32), change


def steps_towards(known: Known, cell: Int[Array, "2"]) -> Int[Array, "H W"]:
    """The SPEC 2 step of every cell towards ``cell`` (``geodesic.step_field``)."""
    dist, _ = geodesic.distance_cells(known.scene.free, cell[None])
    return geodesic.step_field(dist * known.scene.resolution, known.scene.free, known.scene.resolution)[0]


def follow(steps: Int[Array, "H W"], start: Int[Array, "2"], max_path: int):
    """The cells from ``start`` along ``steps`` (at most ``max_path`` steps; the
    loop ends where no step is left), padded with -1; the steps taken; whether it
    ended at a cell without a step (the goal, when it is reachable)."""
    nb = jnp.asarray(NEIGHBOURS)
    h, w = steps.shape
    inside = (start >= 0).all() & (start[0] < h) & (start[1] < w)
    buf = jnp.full((max_path + 1, 2), -1, jnp.int32).at[0].set(jnp.where(inside, start, -1))

    def step_at(cell):
        return jnp.where(inside, steps[cell[0], cell[1]], -1)

    def cond(c):
        i, cell, _ = c
        return (i < max_path) & (step_at(cell) >= 0)

    def body(c):
        i, cell, buf = c
        nxt = (cell + nb[step_at(cell)]).astype(jnp.int32)
        return i + 1, nxt, buf.at[i + 1].set(nxt)

    i, cell, buf = jax.lax.while_loop(cond, body, (jnp.asarray(0, jnp.int32), jnp.clip(start, 0), buf))
    return buf, i, inside & (step_at(cell) < 0)


@entry_point(static_argnames=("n_max", "with_utility", "max_path"))
def online_step(
    known: Known,
    state: OnlineState,
    x: Inputs,
    cfg: OnlineSettings,
    n_max: int = N_MAX,
    with_utility: bool = False,
    max_path: int = 256,
) -> tuple[OnlineState, Step]:
    """One update of the online planner (module doc): pure; ``Planner.update`` is its shell."""
    state = observe(state, x, cfg)
    person = smooth(state, cfg)
    lost = is_lost(state, x.now, cfg)
    robot_cell = jnp.where(jnp.isfinite(x.robot_xy).all(), cell_at(known, x.robot_xy), -1)
    obs = Observation(cell_at(known, person.xy), person.theta, person.speed, state.last_object, jnp.asarray(-1, jnp.int32), robot_cell)
    weighed = weigh(known.params, known.scene, known.fields, known.model, obs, n_max)
    plan, utility = decide(known.scene, known.fields, weighed, known.candidates, with_map=with_utility)
    u_goal = goal_utility(weighed.a, known.fields, state.goal)
    goal, change = choose_goal(state, known, plan, u_goal, weighed.robot, lost, x.now, cfg)
    goal_steps = jax.lax.cond(change, lambda: steps_towards(known, goal), lambda: state.goal_steps)
    path, path_len, complete = follow(goal_steps, jnp.where(robot_cell[0] >= 0, weighed.robot, -1), max_path)
    state = state._replace(
        heading=person.theta,
        goal=goal,
        goal_since=jnp.where(change, x.now, state.goal_since),
        goal_steps=goal_steps,
    )
    u_new = jnp.where(change, plan.utility_max, u_goal)  # U at the goal after this update
    step = Step(plan, person, ~lost, goal, change, u_new, path, path_len, complete & (goal[0] >= 0), state.last_object, utility)
    return state, step


# --------------------------------------------------------------------------- the shell


class Update(NamedTuple):
    """What ``Planner.update`` returns (host values)."""

    stamp: float  # the call's stamp, s (as given)
    status: str  # "ok", "no_track", "lost", "person_off_map", "robot_off_map", "nothing_reachable", "robot_cut_off"
    goal: tuple[int, int] | None  # the goal cell (row, col) to drive to; None before the first
    goal_pose: tuple[float, float, float] | None  # (x, y, yaw) in the map frame: the goal cell's centre, facing the person
    new_goal: bool  # the goal changed at this call (send it)
    target: tuple[int, int] | None  # the planner's own target at this call (before the goal policy)
    utility: float  # U at ``target``
    goal_utility: float  # U at ``goal`` under this call's belief
    path: np.ndarray  # int [n, 2]: cells from the robot's cell to the goal (empty without a robot pose)
    path_complete: bool  # ``path`` ends at the goal
    belief: np.ndarray  # float [n_max, K]: bel^1 .. bel^n_max
    w: np.ndarray  # float [n_max]: w(1) .. w(n_max)
    person: tuple[float, float, float, float] | None  # smoothed (x, y, yaw, speed) in the map frame
    last_object: int  # the object last used; -1 unknown
    track_id: int | None  # the track followed at this call
    utility_map: np.ndarray | None  # float [H, W] when asked for


_STATUS = {PERSON_NOT_SNAPPED: "person_off_map", ROBOT_NOT_SNAPPED: "robot_off_map", NOTHING_REACHABLE: "nothing_reachable"}


class Planner:
    """The online planner (module doc): ``Planner(env)``, then ``update(...)`` at every
    observation.

    ``env``: an ``Environment`` or the path of an environment file; ``params`` a
    ``Params`` or a ``{key: value}`` of the planner's settings; ``config`` the
    ``FieldConfig`` of its fields; ``model`` a ``core.planner.Model`` (interaction
    model and help flags; default: uniform, the paper's flags); ``settings`` an
    ``OnlineSettings`` or ``{key: value}`` (base.settings group ``online``);
    ``person_id``: follow only this track; ``max_path``: most cells of a returned
    path (default: ``4 (H + W)``; ``Update.path_complete`` says whether it reached
    the goal)."""

    def __init__(
        self,
        env,
        *,
        params: Params | dict | None = None,
        config: FieldConfig | None = None,
        model: Model | None = None,
        settings: OnlineSettings | dict | None = None,
        n_max: int = N_MAX,
        person_id: int | None = None,
        max_path: int | None = None,
        pruning: Pruning = Pruning(),
    ):
        from jaxplace.formats.environment import Environment, load_environment, to_scene

        if isinstance(env, (str, Path)):
            env = load_environment(env)
        if not isinstance(env, Environment):
            raise TypeError(f"Planner: env must be an Environment or a file path, got {type(env).__name__}")
        if env.num_objects == 0:
            raise ValueError("Planner: the environment has no object")
        self.env = env
        self.frame = env.frame
        self.n_max = int(n_max)
        self.person_id = person_id
        h, w = env.shape
        self.max_path = int(max_path) if max_path is not None else min(h * w, 4 * (h + w))
        self.settings = settings
        params = _params(params)
        config = FieldConfig() if config is None else config
        model = default_model() if model is None else model
        scene = to_scene(env)
        fields = prepare(scene, config)
        candidates = prune(scene, fields, model, settings=pruning)
        origin = jnp.asarray(env.origin, jnp.float32)
        self.known = Known(scene, fields, candidates, model, params.as_arrays(), origin)
        labels = grid.components_host(env.free)
        self._labels = labels  # component of every cell (host): whether the robot is cut off
        self._object_labels = {int(labels[int(r), int(c)]) for r, c in env.obj_cell}
        self.reset()

    @property
    def settings(self) -> OnlineSettings:
        """The online settings (dynamic: set them between calls without recompiling)."""
        return self._settings

    @settings.setter
    def settings(self, value: OnlineSettings | dict | None) -> None:
        self._settings = _settings(value)

    # ---- state

    def reset(self) -> None:
        """Forget the person (track, last object, goal); keep the environment."""
        self.state = empty_state(self.env.shape)
        self.epoch: float | None = None
        self.last_seen = -math.inf  # the newest sample's stamp since the epoch (host copy)
        self.track_id: int | None = None
        self.last_xy: tuple[float, float] | None = None

    def snapshot(self):
        """The planner's state (restore it with ``restore``)."""
        return (self.state, self.epoch, self.last_seen, self.track_id, self.last_xy)

    def restore(self, snap) -> None:
        self.state, self.epoch, self.last_seen, self.track_id, self.last_xy = snap

    # ---- one observation

    def choose_track(self, samples: Sequence[TrackSample]) -> TrackSample | None:
        """The sample of the person followed (module doc: the rule for several tracks)."""
        if not samples:
            return None
        if self.person_id is not None:
            return next((s for s in samples if int(s.track_id) == self.person_id), None)
        if self.track_id is not None:
            same = next((s for s in samples if int(s.track_id) == self.track_id), None)
            if same is not None:
                return same
        if self.last_xy is not None:
            return min(samples, key=lambda s: (math.hypot(s.x - self.last_xy[0], s.y - self.last_xy[1]), int(s.track_id)))
        return min(samples, key=lambda s: int(s.track_id))

    def update(
        self,
        observation: TrackSample | Sequence[TrackSample] | None = None,
        robot_pose: Sequence[float] | None = None,
        *,
        events: Sequence[Interaction] = (),
        stamp: float | None = None,
        with_utility: bool = False,
    ) -> Update:
        """Update from one observation (module doc) and return the goal.

        ``observation``: a ``TrackSample``, a list of them (several people), or
        ``None`` (nobody seen at this call: give ``stamp``); ``robot_pose``: the
        robot's ``(x, y[, yaw])`` in the map frame, or ``None``; ``events``:
        interactions since the last call (the newest of the followed person's
        counts); ``stamp``: the call's time (default: the followed person's sample's,
        else the newest sample's);
        ``with_utility``: also return the utility map (a second compiled program)."""
        samples = [observation] if isinstance(observation, TrackSample) else list(observation or ())
        sample = self.choose_track(samples)
        if stamp is None:
            if not samples:
                raise ValueError("Planner.update: give a stamp when no sample is observed")
            stamp = float(sample.stamp) if sample is not None else max(float(s.stamp) for s in samples)
        stamp = _finite(stamp, "stamp")
        if self.epoch is None:
            self.epoch = stamp
        now = stamp - self.epoch
        if sample is not None:
            for name in ("stamp", "x", "y"):
                _finite(getattr(sample, name), f"sample.{name}")
            if sample.stamp - self.epoch < self.last_seen:
                raise ValueError(f"Planner.update: sample.stamp {sample.stamp} is older than the last sample's")
        event = self._event(events, sample.track_id if sample is not None else self.track_id)
        if robot_pose is not None and len(robot_pose) < 2:
            raise ValueError("Planner.update: robot_pose must be (x, y) or (x, y, yaw)")
        yaw_ok = sample is not None and math.isfinite(sample.yaw_var) and math.isfinite(sample.yaw)
        x = Inputs(
            np.float32(now),
            np.bool_(sample is not None),
            np.float32(sample.stamp - self.epoch if sample is not None else now),
            np.asarray([sample.x, sample.y] if sample is not None else [0.0, 0.0], np.float32),
            np.asarray([sample.vx, sample.vy] if sample is not None else [np.nan, np.nan], np.float32),
            np.float32(sample.yaw if yaw_ok else np.nan),
            np.int32(event),
            np.asarray(robot_pose[:2] if robot_pose is not None else [np.nan, np.nan], np.float32),
        )
        self.state, step = online_step(
            self.known, self.state, x, self._settings, n_max=self.n_max, with_utility=with_utility, max_path=self.max_path
        )
        if sample is not None:
            self.track_id = int(sample.track_id)
            self.last_seen = float(np.float32(sample.stamp - self.epoch))
        return self._result(stamp, jax.device_get(step), self.last_seen > -math.inf)

    def _event(self, events: Sequence[Interaction], track_id: int | None) -> int:
        from jaxplace.base.errors import Where

        mine = [e for e in events if track_id is None or int(e.track_id) == track_id]
        if not mine:
            return -1
        e = max(mine, key=lambda e: float(e.stamp))
        return self.env.object_index(e.object, Where(field="events"))

    def _result(self, stamp: float, s: Step, seen: bool) -> Update:
        plan = s.plan
        if not seen:
            status = "no_track"
        elif not bool(s.tracking):
            status = "lost"
        else:
            status = _STATUS.get(int(plan.status), "ok")
        if status == "ok" and float(plan.utility_max) == 0.0:
            r, c = (int(v) for v in plan.target)  # utility 0: the robot stays at its own cell
            if int(self._labels[r, c]) not in self._object_labels:
                status = "robot_cut_off"
        has_goal = int(s.goal[0]) >= 0
        person = None
        if seen:
            px, py = (float(v) for v in s.person.xy)
            person = (px, py, float(frames.yaw_of_theta(float(s.person.theta))), float(s.person.speed))
            self.last_xy = (px, py)
        goal_pose = None
        if has_goal:
            gx, gy = frames.centre_of(self.frame, int(s.goal[0]), int(s.goal[1]))
            yaw = math.atan2(person[1] - gy, person[0] - gx) if person and (person[0], person[1]) != (gx, gy) else 0.0
            goal_pose = (float(gx), float(gy), float(yaw))
        n = int(s.path_len) + 1 if int(s.path[0, 0]) >= 0 else 0
        valid = bool(plan.valid)
        return Update(
            stamp=stamp,
            status=status,
            goal=(int(s.goal[0]), int(s.goal[1])) if has_goal else None,
            goal_pose=goal_pose,
            new_goal=bool(s.new_goal),
            target=(int(plan.target[0]), int(plan.target[1])) if valid else None,
            utility=float(plan.utility_max),
            goal_utility=float(s.goal_utility),
            path=np.asarray(s.path[:n]) if has_goal else np.zeros((0, 2), np.int32),
            path_complete=bool(s.path_complete),
            belief=np.asarray(plan.belief),
            w=np.asarray(plan.w),
            person=person,
            last_object=int(s.last_object),
            track_id=self.track_id,
            utility_map=None if s.utility is None else np.asarray(s.utility),
        )


def _finite(x, name: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"Planner.update: {name} must be a number, got {x!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"Planner.update: {name} must be finite, got {x!r}")
    return v


def _settings(s) -> OnlineSettings:
    if s is None:
        return OnlineSettings().as_arrays()
    if isinstance(s, OnlineSettings):
        values = {k: float(v) for k, v in s._asdict().items()}
    else:
        values = {**OnlineSettings()._asdict(), **dict(s)}
        unknown = set(values) - set(OnlineSettings._fields)
        if unknown:
            raise ValueError(f"Planner: unknown online setting(s) {', '.join(sorted(unknown))} (known: {', '.join(OnlineSettings._fields)})")
    for k, v in values.items():
        settings.check(k, v)
    return OnlineSettings(**values).as_arrays()


def _params(p) -> Params:
    if p is None:
        return Params()
    if isinstance(p, Params):
        return p
    values = dict(p)
    unknown = set(values) - set(Params._fields)
    if unknown:
        raise ValueError(f"Planner: unknown planner setting(s) {', '.join(sorted(unknown))} (known: {', '.join(Params._fields)})")
    for k, v in values.items():
        settings.check(k, v)
    return Params(**values)


__all__ = [
    "MAX_TRACK_SAMPLES",
    "Known",
    "OnlineSettings",
    "OnlineState",
    "Planner",
    "Step",
    "Update",
    "choose_goal",
    "online_step",
    "smooth",
]
