"""The perception step (``robot.perception``): the torso yaw of synthetic keypoints
(rotated, leaning, noisy, mirrored, degenerate), the interaction test, the
observations built from a keypoint sequence and the events of a track alone."""

from __future__ import annotations

import math
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplace.robot import perception as pc
from jaxplace.robot.perception import PerceptionSettings
from jaxplace.robot.track import Interaction, TrackSample

ROOT = Path(__file__).resolve().parents[2]
WIDTH, HEIGHT = 0.4, 0.5  # m, shoulder and hip width, hip-to-shoulder height
CENTRE = (1.5, -2.0, 1.2)  # m, where the synthetic torso stands (map frame)
DEG = math.pi / 180


def wrap(a):
    return (np.asarray(a, np.float64) + math.pi) % (2 * math.pi) - math.pi


def body_to_map(yaw, centre, points, lean=0.0, roll=0.0):
    """Points ``[..., 3]`` given as (forward, left, up) about a torso centre, rolled by
    ``roll`` (the left side up), leaned forward by ``lean`` (the top towards the
    front), turned to ``yaw`` and moved to ``centre`` (map frame). Neither tilt turns
    the torso normal out of its vertical plane: the torso yaw is ``yaw``."""
    cl, sl, cr, sr, cy, sy = (f(a) for a in (lean, roll, yaw) for f in (math.cos, math.sin))
    lean_m = np.array([[cl, 0, sl], [0, 1, 0], [-sl, 0, cl]])
    roll_m = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    yaw_m = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return np.asarray(points) @ (yaw_m @ lean_m @ roll_m).T + np.asarray(centre)


#: The torso corners in the body frame, in JOINTS order (left/right shoulder, left/right hip).
CORNERS = np.array(
    [[0, WIDTH / 2, HEIGHT / 2], [0, -WIDTH / 2, HEIGHT / 2], [0, WIDTH / 2, -HEIGHT / 2], [0, -WIDTH / 2, -HEIGHT / 2]]
)


def torso(yaw, lean=0.0, roll=0.0, centre=CENTRE):
    """``[4, 3]``: the four torso keypoints of a person with torso yaw ``yaw``."""
    return body_to_map(yaw, centre, CORNERS, lean, roll)


def corners(points):
    """The four keypoint arrays ``[..., 3]`` of ``points`` ``[..., 4, 3]`` (float32)."""
    p = np.asarray(points, np.float32)
    return tuple(jnp.asarray(p[..., i, :]) for i in range(4))


# --------------------------------------------------------------------------- torso yaw


def test_a_person_facing_x_with_the_left_shoulder_at_plus_y_has_yaw_zero():
    ls, rs, lh, rh = ([0.0, 0.2, 1.45], [0.0, -0.2, 1.45], [0.0, 0.2, 0.95], [0.0, -0.2, 0.95])
    points = corners([ls, rs, lh, rh])
    normal = np.asarray(pc.torso_normal(*points))
    np.testing.assert_allclose(normal, [WIDTH * HEIGHT, 0.0, 0.0], atol=1e-6)  # forward, the rectangle's area long
    yaw, defined = pc.torso_yaw(*points)
    assert bool(defined) and abs(float(yaw)) < 1e-6
    np.testing.assert_allclose(float(pc.torso_yaw_var(*points, 0.02)), (0.02 / WIDTH) ** 2, rtol=1e-5)


@pytest.mark.parametrize("lean, roll", [(0.0, 0.0), (0.35, 0.0), (-0.2, 0.0), (1.0, 0.0), (0.3, 0.25)])
def test_the_torso_yaw_comes_back_within_a_degree_over_a_sweep_of_headings(lean, roll):
    yaws = np.arange(-math.pi, math.pi, 10 * DEG)  # 36 headings
    points = np.stack([torso(y, lean, roll) for y in yaws])  # [36, 4, 3]
    yaw, defined = pc.torso_yaw(*corners(points))
    assert np.all(np.asarray(defined))
    assert np.max(np.abs(wrap(np.asarray(yaw) - yaws))) < 1 * DEG


def test_a_torso_lying_flat_seen_edge_on_or_missing_a_keypoint_has_no_yaw():
    cases = {
        "leaning 70 degrees": (torso(0.5, lean=70 * DEG), True),  # cos 70 = 0.34 >= MIN_FLOOR_NORMAL
        "leaning 80 degrees": (torso(0.5, lean=80 * DEG), False),  # cos 80 = 0.17
        "lying on its back": (torso(0.5, lean=-90 * DEG), False),
        "shoulders and hips 4 mm wide": (body_to_map(0.5, CENTRE, CORNERS * [1, 0.01, 1]), False),  # < MIN_EDGE
        "corners on one line": (np.asarray(CENTRE) + np.outer([0.5, 0.1, -0.1, -0.5], [0.0, 0.6, 0.8]), False),
        "one point": (np.tile(np.asarray(CENTRE), (4, 1)), False),
        "a keypoint missing": (np.where(np.arange(4)[:, None] == 2, np.nan, torso(0.5)), False),
    }
    points = np.stack([p for p, _ in cases.values()])
    yaw, defined = pc.torso_yaw(*corners(points))
    var = np.asarray(pc.torso_yaw_var(*corners(points), 0.02))
    assert dict(zip(cases, np.asarray(defined).tolist(), strict=True)) == {k: d for k, (_, d) in cases.items()}
    undefined = ~np.asarray(defined)
    assert np.all(np.isnan(np.asarray(yaw)[undefined])) and np.all(np.isinf(var[undefined]))
    assert abs(wrap(float(yaw[0]) - 0.5)) < 1 * DEG and np.isfinite(var[0])


def test_noise_on_the_keypoints_moves_the_yaw_as_its_variance_says():
    """2 cm (per axis) Gaussian noise on every torso keypoint, 1000 seeded draws.

    Only the left-right edge tells the heading: for a 0.4 m wide torso the yaw's
    standard deviation is 0.02 / 0.4 rad = 2.9 degrees (``torso_yaw_var``), so its
    99th percentile (2.58 std) is 7.4 degrees: no estimator from four keypoints does
    better. What is checked: the RMS error is below 5 degrees and matches the variance;
    with noise of 2 cm RMS in 3-D (1.15 cm per axis) the 99th percentile is below 5
    degrees; the mean of the four corner normals beats one corner's normal."""
    rng = np.random.default_rng(26)
    true_yaw = 0.7
    clean = torso(true_yaw, lean=0.2)
    predicted = math.sqrt(float(pc.torso_yaw_var(*corners(clean), 0.02)))
    assert predicted == pytest.approx(0.02 / (WIDTH * math.cos(0.2)), rel=1e-4)  # leaning: the depth noise counts too

    draws = clean + rng.normal(0.0, 0.02, (1000, 4, 3))  # [1000, 4, 3]
    yaw, defined = pc.torso_yaw(*corners(draws))
    assert np.all(np.asarray(defined))
    err = wrap(np.asarray(yaw) - true_yaw)
    rms = math.sqrt(np.mean(err**2))
    assert rms < 5 * DEG
    assert rms == pytest.approx(predicted, rel=0.1)

    ls, rs, lh, _ = corners(draws)
    one = np.asarray(jnp.cross(ls - rs, ls - lh))  # the left shoulder's corner alone
    err_one = wrap(np.arctan2(one[:, 1], one[:, 0]) - true_yaw)
    assert math.sqrt(np.mean(err_one**2)) > 1.25 * rms  # about sqrt(2) times

    small = clean + rng.normal(0.0, 0.02 / math.sqrt(3), (1000, 4, 3))
    yaw_small, _ = pc.torso_yaw(*corners(small))
    assert np.percentile(np.abs(wrap(np.asarray(yaw_small) - true_yaw)), 99) < 5 * DEG


def test_swapping_the_left_and_right_labels_turns_the_heading_round():
    yaws = np.array([-2.5, -0.4, 0.0, 1.0, 3.0])
    points = np.stack([torso(y, lean=0.3) for y in yaws])
    mirrored = points[:, [1, 0, 3, 2]]  # right shoulder labelled left, ...
    yaw, _ = pc.torso_yaw(*corners(points))
    yaw_m, defined = pc.torso_yaw(*corners(mirrored))
    assert np.all(np.asarray(defined))
    np.testing.assert_allclose(np.abs(wrap(np.asarray(yaw_m) - np.asarray(yaw))), math.pi, atol=1e-5)


def test_the_torso_yaw_batched_equals_one_by_one():
    rng = np.random.default_rng(3)
    points = np.stack([torso(y, lean=0.2) for y in rng.uniform(-math.pi, math.pi, 6)])
    points = points + rng.normal(0.0, 0.01, points.shape)
    points[4, 1] = np.nan  # one undefined
    args = corners(points)
    batched = pc.torso_yaw(*args)
    mapped = jax.jit(jax.vmap(pc.torso_yaw))(*args)
    for i in range(len(points)):
        yaw, defined = pc.torso_yaw(*(a[i] for a in args))
        for got in (batched, mapped):
            assert bool(got[1][i]) == bool(defined)
            np.testing.assert_allclose(float(got[0][i]), float(yaw), rtol=1e-6, atol=1e-6, equal_nan=True)
    assert np.asarray(batched[1]).tolist() == [True, True, True, True, False, True]


def test_the_torso_yaw_is_differentiable_where_defined():
    ls, rs, lh, rh = corners(torso(0.4, lean=0.2))

    def yaw_of(ls):
        return pc.torso_yaw(ls, rs, lh, rh)[0]

    grad = np.asarray(jax.jit(jax.grad(yaw_of))(ls))
    step = 1e-3
    moved = np.asarray(ls) + np.concatenate([np.eye(3), -np.eye(3)]) * step  # [6, 3]: +-step along x, y, z
    others = (jnp.asarray(np.broadcast_to(p, (6, 3))) for p in (rs, lh, rh))
    yaws = np.asarray(pc.torso_yaw(jnp.asarray(moved), *others)[0])
    np.testing.assert_allclose(grad, (yaws[:3] - yaws[3:]) / (2 * step), atol=2e-3)
    assert np.linalg.norm(grad) > 0.5  # moving a shoulder 1 m along the front turns the torso
    flat = corners(torso(0.4, lean=-90 * DEG))  # undefined: a zero gradient, not NaN
    flat_grad = jax.jit(jax.grad(lambda p, q, r, s: pc.torso_yaw(p, q, r, s)[0]))(*flat)
    np.testing.assert_array_equal(np.asarray(flat_grad), 0.0)


# --------------------------------------------------------------------------- interaction


def detect(objects, hands, yaw=0.0, position=(0.0, 0.0), settings=PerceptionSettings()):
    return int(
        pc.detect_interaction(
            jnp.asarray(position, jnp.float32),
            jnp.float32(yaw),
            jnp.asarray(hands, jnp.float32),
            jnp.asarray(objects, jnp.float32),
            settings,
        )
    )


REST = (0.0, -0.25, 0.9)  # the other hand, at the side


def test_an_interaction_needs_the_torso_facing_and_a_hand_close():
    cup = [[0.5, 0.1]]
    assert detect(cup, [[0.45, 0.05, 1.0], REST]) == 0  # facing, hand 7 cm away
    assert detect(cup, [[0.0, 0.25, 0.9], REST]) == -1  # facing, hands at the sides
    assert detect(cup, [[0.45, 0.05, 1.0], REST], yaw=math.pi) == -1  # hand close, facing away
    assert detect(cup, [[0.45, 0.05, 1.0], REST], yaw=60 * DEG) == -1  # 49 degrees off
    assert detect(cup, [[0.45, 0.05, 1.0], [np.nan] * 3]) == 0  # a hand not seen is no hand
    assert detect(cup, [[np.nan] * 3, [np.nan] * 3]) == -1
    assert detect(cup, [[0.45, 0.05, 1.0], REST], yaw=np.nan) == -1  # no heading, no interaction
    assert detect(np.zeros((0, 2)), [[0.45, 0.05, 1.0], REST]) == -1


def test_of_two_candidates_the_one_nearer_a_hand():
    hands = [[0.52, 0.08, 1.0], [0.62, -0.04, 1.0]]  # 2.8 cm from B, 4.5 cm from A
    a, b = [0.6, 0.0], [0.5, 0.1]
    assert detect([a, b], hands) == 1
    assert detect([b, a], hands) == 0
    assert detect([a, b], hands[1:]) == 0  # only the right hand: A is nearer it


def test_the_facing_and_hand_thresholds_are_inclusive():
    objects = jnp.asarray([[0.4, 0.3]], jnp.float32)
    position, yaw = jnp.zeros(2, jnp.float32), jnp.float32(0.1)
    hands = jnp.asarray([[0.38, 0.22, 1.0], REST], jnp.float32)
    angle = np.float32(pc.bearing_error(position, yaw, objects)[0])  # about 36.9 - 5.7 degrees
    dist = np.float32(pc.hand_distance(hands, objects)[0])  # about 8.2 cm
    assert angle == pytest.approx(math.atan2(0.3, 0.4) - 0.1, abs=1e-6) and dist == pytest.approx(
        math.hypot(0.02, 0.08)
    )

    def with_(angle_limit, dist_limit):
        return detect(
            objects,
            hands,
            0.1,
            settings=PerceptionSettings(facing_angle=float(angle_limit), hand_distance=float(dist_limit)),
        )

    below = np.nextafter
    assert with_(angle, dist) == 0
    assert with_(below(angle, np.float32(0)), dist) == -1
    assert with_(angle, below(dist, np.float32(0))) == -1


def test_objects_with_a_height_are_reached_in_space():
    hands = [[0.5, 0.0, 1.0], REST]  # right above the object's floor position
    assert detect([[0.5, 0.0]], hands, settings=PerceptionSettings(hand_distance=0.1)) == 0  # on the floor: 0 m
    assert detect([[0.5, 0.0, 0.8]], hands, settings=PerceptionSettings(hand_distance=0.1)) == -1  # 0.2 m below
    assert detect([[0.5, 0.0, 0.95]], hands, settings=PerceptionSettings(hand_distance=0.1)) == 0
    with pytest.raises(ValueError, match="objects_xy"):
        detect([[0.5, 0.0, 0.9, 1.0]], hands)


def test_detect_interaction_batched_equals_one_by_one():
    objects = jnp.asarray([[0.6, 0.0], [0.5, 0.1], [-0.5, 0.0]], jnp.float32)
    positions = jnp.asarray([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [-1.0, 0.0]], jnp.float32)
    yaws = jnp.asarray([0.0, math.pi, 0.0, 0.0], jnp.float32)
    hands = jnp.asarray(
        [[[0.52, 0.08, 1.0], REST], [[-0.45, 0.0, 1.0], REST], [[0.0, 0.25, 0.9], REST], [[-0.55, 0.05, 1.0], REST]],
        jnp.float32,
    )
    got = np.asarray(pc.detect_interaction(positions, yaws, hands, objects))
    mapped = np.asarray(
        jax.jit(jax.vmap(lambda p, y, h: pc.detect_interaction(p, y, h, objects)))(positions, yaws, hands)
    )
    one = [int(pc.detect_interaction(positions[i], yaws[i], hands[i], objects)) for i in range(4)]
    assert got.tolist() == mapped.tolist() == one == [1, 2, -1, 2]


# --------------------------------------------------------------------------- observations from keypoints

STEP = 0.1  # s between frames
T0 = 100.0  # s, the first frame's stamp
A, B, C = (3.0, 0.0), (2.5, 0.7), (1.5, 0.4)  # objects 0, 1, 2 (floor positions)
OBJECTS = np.array([A, B, C])
SIDES = [(0.0, 0.25, 0.9), (0.0, -0.25, 0.9)]  # (forward, left, z) of the wrists at rest


def frame(x, y, yaw, hands=SIDES):
    """``[6, 3]`` keypoints (JOINTS order) of a person at ``(x, y)`` with yaw ``yaw``;
    ``hands`` as (forward, left, z) about the torso centre."""
    points = torso(yaw, centre=(x, y, 1.2))
    wrists = body_to_map(yaw, (x, y, 0.0), hands)
    return np.concatenate([points, wrists])


def walk_turn_reach():
    """The person walks along +x from (0, 0) to (2.5, 0) (frames 0-25), reaching once,
    for one frame, for C beside the path (frame 10); turns left to face +y (26-30);
    reaches for B in front (31-40, 1 s); stands (41-45). Frame 5 misses the left
    shoulder, frame 7 the whole torso."""
    frames, yaws = [], []
    for i in range(46):
        x = min(i, 25) * 0.1
        yaw = 0.0 if i <= 25 else min(i - 25, 5) * math.pi / 10
        hands = SIDES
        if i == 10:
            hands = [(0.45, 0.35, 1.0), SIDES[1]]  # the left hand at (1.45, 0.35): 7 cm from C
        if 31 <= i <= 40:
            hands = [SIDES[0], (0.5, -0.1, 1.0)]  # the right hand at (2.6, 0.5): 22 cm from B
        frames.append(frame(x, 0.0, yaw, hands))
        yaws.append(yaw)
    keypoints = np.stack(frames)
    keypoints[5, 0] = np.nan
    keypoints[7, :4] = np.nan
    return T0 + STEP * np.arange(46), keypoints, np.array(yaws)


def test_the_observations_of_a_walk_a_turn_and_a_reach():
    stamps, keypoints, yaws = walk_turn_reach()
    samples, events = pc.observe_keypoints(stamps, keypoints, OBJECTS, track_id=7)
    kept = [i for i in range(46) if i != 7]  # frame 7 has no torso keypoint
    assert [s.stamp for s in samples] == pytest.approx(stamps[kept].tolist())
    assert all(
        isinstance(s, TrackSample) and s.track_id == 7 and math.isnan(s.vx) and math.isnan(s.vy) for s in samples
    )
    x = np.array([s.x for s in samples])
    y = np.array([s.y for s in samples])
    np.testing.assert_allclose(x, np.minimum(kept, 25) * 0.1, atol=1e-5)
    want_y = np.where(np.array(kept) == 5, -WIDTH / 6, 0.0)  # frame 5: the mean of the three keypoints seen
    np.testing.assert_allclose(y, want_y, atol=1e-5)

    yaw = np.array([s.yaw for s in samples])
    var = np.array([s.yaw_var for s in samples])
    missing = np.array(kept) == 5
    assert np.isnan(yaw[missing]).all() and np.isinf(var[missing]).all()
    assert np.max(np.abs(wrap(yaw[~missing] - yaws[kept][~missing]))) < 0.01 * DEG
    np.testing.assert_allclose(var[~missing], (0.02 / WIDTH) ** 2, rtol=1e-4)

    assert events == [Interaction(pytest.approx(stamps[31]), 1, 7)]  # B, at the reach's first frame


def test_the_debounce_drops_short_runs_of_detections():
    stamps, keypoints, _ = walk_turn_reach()
    frames = pc.frame_features(jnp.asarray(keypoints, jnp.float32), jnp.asarray(OBJECTS, jnp.float32))
    detected = np.asarray(frames.detected)
    assert detected.tolist() == [-1] * 10 + [2] + [-1] * 20 + [1] * 10 + [-1] * 5  # one frame on C, ten on B
    for debounce, want in [(0.0, [(10, 2), (31, 1)]), (0.2, [(31, 1)]), (0.9, [(31, 1)]), (1.0, [])]:
        # the reach lasts 0.9 s from its first frame to its last (1e-9: the stamps' rounding)
        debounce = max(debounce - 1e-9, 0.0)
        assert pc.detection_runs(stamps, detected, debounce) == want
        _, events = pc.observe_keypoints(stamps, keypoints, OBJECTS, PerceptionSettings(detection_debounce=debounce))
        assert [(e.stamp, e.object) for e in events] == [(pytest.approx(stamps[i]), k) for i, k in want]
    split = np.where(np.arange(46) == 35, -1, detected)  # a frame lost mid-reach: runs of 0.3 and 0.4 s
    assert pc.detection_runs(stamps, split, 0.25) == [(31, 1), (36, 1)]
    assert pc.detection_runs(stamps, split, 0.35) == [(36, 1)]


def test_observe_keypoints_checks_its_shapes_and_stamps():
    """Wrong shapes are refused: by the function's own check (ValueError), or first by
    the jaxtyping annotations where beartype checks them (TypeError)."""
    stamps, keypoints, _ = walk_turn_reach()
    with pytest.raises((ValueError, TypeError), match="keypoints"):
        pc.observe_keypoints(stamps, keypoints[:, :5], OBJECTS)
    with pytest.raises((ValueError, TypeError), match="keypoints"):
        pc.observe_keypoints(stamps[:-1], keypoints, OBJECTS)
    with pytest.raises(ValueError, match="increasing"):
        pc.observe_keypoints(stamps[::-1].copy(), keypoints, OBJECTS)


# --------------------------------------------------------------------------- events from a track alone


def test_track_events_report_a_stay_when_its_dwell_is_reached():
    dt = 0.25  # s, exact in binary: the dwell is reached exactly on a sample
    objects = np.array([[0.0, 0.0], [2.0, 0.0], [2.6, 0.0]])
    path = (
        [(-3.0, 0.0)] * 4  # 0.00-0.75: away
        + [(0.3, 0.1)] * 13  # 1.00-4.00: at object 0 for 3 s: reached at 3.00
        + [(2.0, 0.4)] * 6  # 4.25-5.50: at object 1 for 1.25 s: too short
        + [(5.0, 5.0)]  # 5.75: away
        + [(2.4, 0.0)] * 10  # 6.00-8.25: within the radius of objects 1 and 2, nearer 2: reached at 8.00
        + [(2.05, 0.0)]  # 8.50: at object 1 ...
        + [(np.nan, np.nan)]  # 8.75: ... lost ...
        + [(2.05, 0.0)] * 9  # 9.00-11.00: ... and a new stay of 2.0 s: reached at 11.00 (inclusive)
    )
    samples = [TrackSample(dt * i, x, y, track_id=1) for i, (x, y) in enumerate(path)]
    other = [TrackSample(4.0 + dt * i, 0.1, -0.2, track_id=2) for i in range(10)]  # object 0 from 4.0: at 6.0
    events = pc.track_events(other[::-1] + samples, objects)  # any order in, time order out
    assert events == [Interaction(3.0, 0, 1), Interaction(6.0, 0, 2), Interaction(8.0, 2, 1), Interaction(11.0, 1, 1)]
    shorter = pc.track_events(samples, objects, PerceptionSettings(event_dwell=1.0))
    assert shorter == [Interaction(2.0, 0, 1), Interaction(5.25, 1, 1), Interaction(7.0, 2, 1), Interaction(10.0, 1, 1)]
    wide = pc.track_events(samples, objects, PerceptionSettings(event_radius=3.2))  # (-3, 0) is 3 m from object 0
    assert wide[0] == Interaction(2.0, 0, 1)  # the stay starts at 0.0
    assert pc.track_events([], objects) == [] and pc.track_events(samples, np.zeros((0, 2))) == []


# --------------------------------------------------------------------------- the page


def test_the_python_example_of_docs_perception_runs():
    text = (ROOT / "docs" / "robot.md").read_text()
    blocks = [b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "from jaxplace.robot import perception" in b]
    assert len(blocks) == 1
    exec(compile(blocks[0], "docs/robot.md", "exec"), {})
