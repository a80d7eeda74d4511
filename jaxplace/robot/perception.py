"""The paper's perception step (Sec. III-B): the torso heading from shoulder and hip
keypoints, interaction detection, and the online planner's observations
(``robot.track``) from keypoint frames or from a track alone.

Everything is in the robot's metric map frame (``base.frame``: ``x``, ``y`` in metres,
``z`` up, yaw counter-clockwise from ``x``).

* **Torso heading.** The four torso keypoints span a rectangle. At each corner the
  cross product of its two edges, (left - right) x (shoulder - hip), is a normal of
  the rectangle pointing out of the person's chest: the orientation comes from the
  labels, so a person seen from behind is not turned round. The torso normal is the
  mean of the four corner normals (noise on one keypoint moves two of the four), its
  floor projection gives the yaw, ``atan2(n_y, n_x)``. It is undefined when the
  rectangle is seen edge-on or lies flat (``MIN_FLOOR_NORMAL``).
* **Interaction.** The person interacts with object ``k`` when the torso faces it
  (the angle between the torso yaw and the direction from the torso centre to the
  object, on the floor, is at most ``facing_angle``) and a wrist is close to it (at
  most ``hand_distance``). Of several such objects, the one nearest a wrist.
* **Observations.** ``observe_keypoints`` turns keypoint frames into
  ``TrackSample``s and debounced ``Interaction``s; ``track_events`` gives
  interactions from a track alone (the person stays near an object).

The array functions are pure ``jax.numpy`` entry points (``base.entry``): a plain
call runs one compiled program per argument shape, a call under a user's ``jit``,
``vmap`` or ``grad`` traces into it; they broadcast over leading axes and are
differentiable where defined. Their settings are ``PerceptionSettings``, whose values
are arguments of the compiled programs (a new value compiles nothing).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from jaxplace.base import settings as declared
from jaxplace.base.entry import entry_point
from jaxplace.robot.track import Interaction, TrackSample


class PerceptionSettings(declared.group_tuple("PerceptionSettings", "perception")):
    """The perception step's settings (host floats)."""

    __slots__ = ()


PerceptionSettings.__doc__ += "\n\n" + declared.describe("perception")

#: The keypoint layout of ``observe_keypoints``: a frame is ``[len(JOINTS), 3]``, one
#: ``(x, y, z)`` per joint in this order, NaN for a keypoint not seen.
JOINTS = ("left_shoulder", "right_shoulder", "left_hip", "right_hip", "left_wrist", "right_wrist")
TORSO = slice(0, 4)  # the four torso keypoints of JOINTS
HANDS = slice(4, 6)  # the two wrists of JOINTS

#: The torso yaw is defined when the floor projection of the torso normal is at least
#: this fraction of ``|left-right edge| * |shoulder-hip edge|`` (the length the normal
#: has for an upright rectangle), that is ``sin(angle between the edges) * cos(the
#: normal's elevation)`` (mean edges, ``_edges``). 0.25 accepts a torso leaning up to
#: 75 degrees from upright and rejects one lying flat and four corners nearly on one
#: line (a torso seen edge-on whose depth collapsed: sin 14.5 degrees = 0.25).
MIN_FLOOR_NORMAL = 0.25
#: ... and when both mean edges are at least this long (m): a torso is 0.2-0.5 m wide
#: and tall; shoulders or hips that coincide (a keypoint snapped onto its neighbour)
#: give no normal.
MIN_EDGE = 0.05


def _edges(ls, rs, lh, rh):
    """The mean left-right edge and the mean hip-to-shoulder edge ``[..., 3]``."""
    across = ((ls - rs) + (lh - rh)) / 2
    up = ((ls - lh) + (rs - rh)) / 2
    return across, up


@entry_point
def torso_normal(
    left_shoulder: Float[ArrayLike, "*b 3"],
    right_shoulder: Float[ArrayLike, "*b 3"],
    left_hip: Float[ArrayLike, "*b 3"],
    right_hip: Float[ArrayLike, "*b 3"],
) -> Float[Array, "*b 3"]:
    """The torso's forward normal ``[..., 3]`` (m^2): the mean of the normals at the
    rectangle's four corners, each the cross product of the corner's left-right edge
    and its hip-to-shoulder edge (module doc). Its length is the rectangle's area;
    the mean equals ``across x up`` of the mean edges (``_edges``)."""
    ls, rs, lh, rh = (jnp.asarray(p) for p in (left_shoulder, right_shoulder, left_hip, right_hip))
    corners = (
        jnp.cross(ls - rs, ls - lh),  # left shoulder: to the right shoulder, to the left hip
        jnp.cross(ls - rs, rs - rh),  # right shoulder
        jnp.cross(lh - rh, ls - lh),  # left hip
        jnp.cross(lh - rh, rs - rh),  # right hip
    )
    return (corners[0] + corners[1] + corners[2] + corners[3]) / 4


def _defined(normal, across, up):
    """Whether the floor projection of ``normal`` gives a yaw (``MIN_FLOOR_NORMAL``)."""
    floor = jnp.hypot(normal[..., 0], normal[..., 1])
    wide, tall = jnp.linalg.norm(across, axis=-1), jnp.linalg.norm(up, axis=-1)
    return (jnp.minimum(wide, tall) >= MIN_EDGE) & (floor >= MIN_FLOOR_NORMAL * wide * tall)  # False for NaN


@entry_point
def torso_yaw(
    left_shoulder: Float[ArrayLike, "*b 3"],
    right_shoulder: Float[ArrayLike, "*b 3"],
    left_hip: Float[ArrayLike, "*b 3"],
    right_hip: Float[ArrayLike, "*b 3"],
) -> tuple[Float[Array, "*b"], Bool[Array, "*b"]]:
    """``(yaw, defined)``: the map-frame yaw ``atan2(n_y, n_x)`` of the torso normal
    (in ``(-pi, pi]``; NaN where not defined) and whether it is defined
    (``MIN_FLOOR_NORMAL``, ``MIN_EDGE``; a NaN keypoint makes it undefined).

    A person facing ``+x`` with the left shoulder towards ``+y`` has yaw 0."""
    ls, rs, lh, rh = (jnp.asarray(p) for p in (left_shoulder, right_shoulder, left_hip, right_hip))
    normal = torso_normal(ls, rs, lh, rh)
    defined = _defined(normal, *_edges(ls, rs, lh, rh))
    nx = jnp.where(defined, normal[..., 0], 1.0)  # a safe value where undefined: no NaN gradient
    ny = jnp.where(defined, normal[..., 1], 0.0)
    return jnp.where(defined, jnp.arctan2(ny, nx), jnp.nan), defined


@entry_point
def torso_yaw_var(
    left_shoulder: Float[ArrayLike, "*b 3"],
    right_shoulder: Float[ArrayLike, "*b 3"],
    left_hip: Float[ArrayLike, "*b 3"],
    right_hip: Float[ArrayLike, "*b 3"],
    keypoint_std: Float[ArrayLike, ""],
) -> Float[Array, "*b"]:
    """The variance (rad^2) of ``torso_yaw`` when every keypoint coordinate has
    independent noise of std ``keypoint_std`` (m), to first order; inf where the yaw
    is not defined.

    The normal is ``n = across x up`` (``torso_normal``); the two mean edges are
    independent, each coordinate of variance ``keypoint_std**2``. With
    ``g = (-n_y, n_x, 0) / |n_xy|^2`` the gradient of the yaw with respect to ``n``,
    ``var = keypoint_std**2 * (|up x g|^2 + |g x across|^2)``. For an upright torso of
    width ``w`` this is ``(keypoint_std / w)**2``: only the left-right edge tells the
    heading."""
    ls, rs, lh, rh = (jnp.asarray(p) for p in (left_shoulder, right_shoulder, left_hip, right_hip))
    across, up = _edges(ls, rs, lh, rh)
    normal = torso_normal(ls, rs, lh, rh)
    defined = _defined(normal, across, up)
    floor2 = jnp.where(defined, normal[..., 0] ** 2 + normal[..., 1] ** 2, 1.0)
    g = jnp.stack([-normal[..., 1], normal[..., 0], jnp.zeros_like(normal[..., 0])], axis=-1) / floor2[..., None]
    sq = jnp.sum(jnp.cross(up, g) ** 2, axis=-1) + jnp.sum(jnp.cross(g, across) ** 2, axis=-1)
    return jnp.where(defined, keypoint_std**2 * sq, jnp.inf)


@entry_point
def torso_centre(torso: Float[ArrayLike, "*b 4 3"]) -> Float[Array, "*b 3"]:
    """The mean of the torso keypoints that are seen (``[..., 4, 3]`` in ``JOINTS``
    order; NaN where none is). With one to three seen, the mean of those: off the
    centre by at most half the torso's width or height."""
    torso = jnp.asarray(torso)
    seen = jnp.all(jnp.isfinite(torso), axis=-1, keepdims=True)  # [..., 4, 1]
    count = jnp.sum(seen, axis=-2)  # [..., 1]
    total = jnp.sum(jnp.where(seen, torso, 0.0), axis=-2)
    return jnp.where(count > 0, total / jnp.maximum(count, 1).astype(total.dtype), jnp.nan)


def _bearing_error_one(position_xy, yaw, objects):
    d = objects[:, :2] - position_xy[None, :]  # [K, 2]
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    along = c * d[:, 0] + s * d[:, 1]
    aside = c * d[:, 1] - s * d[:, 0]
    return jnp.arctan2(jnp.abs(aside), along)  # [0, pi]; 0 for an object at the position


@entry_point
def bearing_error(
    position_xy: Float[ArrayLike, "*b 2"], yaw: Float[ArrayLike, "*b"], objects_xy: Float[ArrayLike, "k d"]
) -> Float[Array, "*b k"]:
    """The angle (rad, in ``[0, pi]``) between the yaw and the direction on the floor
    from ``position_xy`` to each object (``objects_xy`` ``[K, 2]``, or ``[K, 3]`` whose
    height is ignored here); 0 for an object at the position itself, NaN for a NaN
    yaw or position."""
    objects = jnp.asarray(objects_xy)
    fn = jnp.vectorize(lambda p, y: _bearing_error_one(p, y, objects), signature="(2),()->(k)")
    return fn(jnp.asarray(position_xy), jnp.asarray(yaw))


def _hand_distance_one(hands, objects):
    dim = objects.shape[1]  # 2: on the floor; 3: in space
    diff = hands[:, None, :dim] - objects[None, :, :]  # [H, K, dim]
    dist = jnp.sqrt(jnp.sum(diff**2, axis=-1))
    return jnp.min(jnp.where(jnp.isnan(dist), jnp.inf, dist), axis=0)  # [K]


@entry_point
def hand_distance(hands_xyz: Float[ArrayLike, "*b h 3"], objects_xy: Float[ArrayLike, "k d"]) -> Float[Array, "*b k"]:
    """The distance (m) from the nearest hand to each object: horizontal for
    ``objects_xy`` ``[K, 2]`` (floor positions), in space for ``[K, 3]`` (positions with
    a height). A NaN hand is not seen; inf when no hand is."""
    objects = jnp.asarray(objects_xy)
    if objects.shape[1] not in (2, 3):
        raise ValueError(f"objects_xy: [K, 2] or [K, 3], got {objects.shape}")
    fn = jnp.vectorize(lambda h: _hand_distance_one(h, objects), signature="(h,c)->(k)")
    return fn(jnp.asarray(hands_xyz))


@entry_point
def facing(
    position_xy: Float[ArrayLike, "*b 2"],
    yaw: Float[ArrayLike, "*b"],
    objects_xy: Float[ArrayLike, "k d"],
    settings: PerceptionSettings = PerceptionSettings(),
) -> Bool[Array, "*b k"]:
    """Whether the torso faces each object: ``bearing_error <= facing_angle``
    (inclusive; False for a NaN yaw)."""
    return bearing_error(position_xy, yaw, objects_xy) <= settings.facing_angle


@entry_point
def detect_interaction(
    position_xy: Float[ArrayLike, "*b 2"],
    yaw: Float[ArrayLike, "*b"],
    hands_xyz: Float[ArrayLike, "*b h 3"],
    objects_xy: Float[ArrayLike, "k d"],
    settings: PerceptionSettings = PerceptionSettings(),
) -> Int[Array, "*b"]:
    """The object the person interacts with, -1 for none: of the objects the torso
    faces (``facing``, from ``position_xy``, the torso centre on the floor) with a hand
    within ``hand_distance`` of it (inclusive; ``hand_distance`` says horizontal or in
    space), the one nearest a hand (the lowest index of equally near ones)."""
    objects = jnp.asarray(objects_xy)
    dist = hand_distance(hands_xyz, objects)  # [..., K]
    if objects.shape[0] == 0:
        return jnp.full(dist.shape[:-1], -1, jnp.int32)
    ok = facing(position_xy, yaw, objects, settings) & (dist <= settings.hand_distance)
    nearest = jnp.argmin(jnp.where(ok, dist, jnp.inf), axis=-1).astype(jnp.int32)
    return jnp.where(jnp.any(ok, axis=-1), nearest, jnp.int32(-1))


class Frames(NamedTuple):
    """What ``frame_features`` computes per keypoint frame."""

    position: Float[Array, "T 2"]  # m, the torso centre on the floor; NaN: no torso keypoint seen
    yaw: Float[Array, " T"]  # rad; NaN: not defined
    yaw_var: Float[Array, " T"]  # rad^2; inf where the yaw is NaN
    detected: Int[Array, " T"]  # the object interacted with, -1: none


@entry_point
def frame_features(
    keypoints: Float[ArrayLike, "T 6 3"],
    objects_xy: Float[ArrayLike, "k d"],
    settings: PerceptionSettings = PerceptionSettings(),
) -> Frames:
    """The perception step on every frame at once (one program, broadcast over ``T``):
    keypoints in the ``JOINTS`` layout, NaN where not seen."""
    kp = jnp.asarray(keypoints)
    torso = kp[:, TORSO]
    ls, rs, lh, rh = (torso[:, i] for i in range(4))
    position = torso_centre(torso)[:, :2]
    yaw, _ = torso_yaw(ls, rs, lh, rh)
    yaw_var = torso_yaw_var(ls, rs, lh, rh, settings.keypoint_std)
    detected = detect_interaction(position, yaw, kp[:, HANDS], objects_xy, settings)
    return Frames(position, yaw, yaw_var, detected)


def detection_runs(
    stamps: Float[np.ndarray, " T"], detected: Int[np.ndarray, " T"], debounce: float
) -> list[tuple[int, int]]:
    """``(frame, object)`` at the first frame of each run of consecutive frames
    detecting the same object that lasts at least ``debounce`` seconds (from its first
    frame's stamp to its last's). A frame without a detection ends a run."""
    if len(detected) == 0:
        return []
    start = np.flatnonzero(np.r_[True, detected[1:] != detected[:-1]])
    end = np.r_[start[1:] - 1, len(detected) - 1]
    keep = (detected[start] >= 0) & (stamps[end] - stamps[start] >= debounce)
    return [(int(i), int(detected[i])) for i in start[keep]]


class Observations(NamedTuple):
    """What ``observe_keypoints`` gives the online planner."""

    samples: list[TrackSample]  # one per frame with a torso keypoint seen
    events: list[Interaction]  # in time order


def observe_keypoints(
    stamps: Float[ArrayLike, " T"],
    keypoints: Float[ArrayLike, "T 6 3"],
    objects_xy: Float[ArrayLike, "k d"],
    settings: PerceptionSettings = PerceptionSettings(),
    track_id: int = 0,
) -> Observations:
    """The online planner's inputs from keypoint frames of one person (``JOINTS``
    layout, map frame, NaN where not seen; ``stamps`` in seconds, increasing).

    A frame with a torso keypoint seen gives a ``TrackSample``: the torso centre on
    the floor (``torso_centre``), its yaw and ``torso_yaw_var`` (with
    ``keypoint_std``), or NaN and inf where the yaw is not defined; no velocity (the
    online planner smooths positions itself). An ``Interaction`` with object ``k`` (its
    index in ``objects_xy``) is reported at the first frame of each run of detections
    of ``k`` lasting at least ``detection_debounce`` (``detection_runs``)."""
    stamps = np.asarray(stamps, np.float64)
    kp = np.asarray(keypoints, np.float32)
    if stamps.ndim != 1 or kp.shape != (len(stamps), len(JOINTS), 3):
        raise ValueError(f"keypoints: [T, {len(JOINTS)}, 3] with stamps [T], got {kp.shape} and {stamps.shape}")
    if np.any(np.diff(stamps) <= 0) or not np.all(np.isfinite(stamps)):
        raise ValueError("stamps: finite and increasing")
    frames = Frames(*(np.asarray(a) for a in frame_features(kp, jnp.asarray(objects_xy, jnp.float32), settings)))
    samples = [
        TrackSample(float(t), float(p[0]), float(p[1]), yaw=float(y), yaw_var=float(v), track_id=track_id)
        for t, p, y, v in zip(stamps, frames.position, frames.yaw, frames.yaw_var, strict=True)
        if np.isfinite(p).all()
    ]
    runs = detection_runs(stamps, frames.detected, settings.detection_debounce)
    events = [Interaction(float(stamps[i]), k, track_id) for i, k in runs]
    return Observations(samples, events)


def track_events(
    samples: Sequence[TrackSample],
    objects_xy: Float[ArrayLike, "k d"],
    settings: PerceptionSettings = PerceptionSettings(),
) -> list[Interaction]:
    """Interactions from person tracks alone (a replayed bag without an event topic):
    while a track's consecutive samples stay within ``event_radius`` (on the floor) of
    the same object, the nearest one within it, for at least ``event_dwell`` seconds,
    one ``Interaction`` with that object, stamped with the first sample at which the
    dwell is reached (the moment it is known). Each track (``track_id``) on its own, its
    samples in time order; a sample nearer another object, farther than the radius or
    without a position ends a stay. Events in time order."""
    objects = np.asarray(objects_xy, np.float64)
    if objects.ndim != 2 or objects.shape[1] not in (2, 3):
        raise ValueError(f"objects_xy: [K, 2] or [K, 3], got {objects.shape}")
    if len(samples) == 0 or len(objects) == 0:
        return []
    stamp = np.array([s.stamp for s in samples], np.float64)
    xy = np.array([(s.x, s.y) for s in samples], np.float64)
    ids = np.array([s.track_id for s in samples])
    order = np.lexsort((stamp, ids))
    stamp, xy, ids = stamp[order], xy[order], ids[order]
    dist = np.linalg.norm(xy[:, None, :] - objects[None, :, :2], axis=-1)  # [N, K]
    nearest = np.argmin(np.where(np.isnan(dist), np.inf, dist), axis=1)
    label = np.where(dist[np.arange(len(dist)), nearest] <= settings.event_radius, nearest, -1)  # NaN: -1
    new_run = np.r_[True, (label[1:] != label[:-1]) | (ids[1:] != ids[:-1])]
    run_start = np.maximum.accumulate(np.where(new_run, np.arange(len(label)), 0))
    reached = (label >= 0) & (stamp - stamp[run_start] >= settings.event_dwell)
    first = reached & (new_run | ~np.r_[False, reached[:-1]])
    events = [Interaction(float(stamp[i]), int(label[i]), _plain(ids[i])) for i in np.flatnonzero(first)]
    return sorted(events, key=lambda e: e.stamp)


def _plain(track_id):
    """A numpy scalar as the Python value it holds."""
    return track_id.item() if hasattr(track_id, "item") else track_id


__all__ = [
    "HANDS",
    "JOINTS",
    "MIN_EDGE",
    "MIN_FLOOR_NORMAL",
    "TORSO",
    "Frames",
    "Observations",
    "PerceptionSettings",
    "bearing_error",
    "detect_interaction",
    "detection_runs",
    "facing",
    "frame_features",
    "hand_distance",
    "observe_keypoints",
    "torso_centre",
    "torso_normal",
    "torso_yaw",
    "torso_yaw_var",
    "track_events",
]
