"""The highway world against docs/highway.md: dynamics, features, violations, grids, filter, difficulty."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from ard_pp.env import base, highway
from ard_pp.env.highway import FEATURES, INITIAL_TASKS, HighwayWorld

# A constructed step: ego at (0.05, 0.1) heading +y at speed 1, steering 0.2, accelerating 2.0,
# at time 2 (so the other cars have moved 0.25 along +y).
STATE = jnp.array([0.05, 0.1, math.pi / 2, 1.0])
CONTROL = jnp.array([0.2, 2.0])
TASK = jnp.array([0.3, -0.2, -0.1, 0.4, 0.1, -0.5])
TIME = 2.0
# Values worked out by hand from the formulas of docs/highway.md (see the comments for the terms).
EXPECTED_FEATURES = {
    # car0 at offset (-0.05, 0.45), car1 at (-0.18, -0.05): -(0.20890 + 0.00025)
    "dist_cars": -0.2091615616,
    # |x - (-0.13)| = 0.18 under N(0, 0.16)
    "dist_lanes": 1.3242290361,
    # |x - 0.13| = 0.08
    "dist_far_lanes": 2.2004082923,
    # cone0 at offset (0.15, -0.3), cone1 at (-0.05, 0.6)
    "dist_objects": -0.9430038745,
    # -(min(1.0 - 0.8, 0.5))^2
    "speed": -0.04,
    # -(0.2^2 + min(2.0, 1.5)^2): the accel cap applies
    "control": -2.29,
    "speed_over": -0.04,
    "speed_under": 0.0,
    "control_brake": 0.0,
    "bias": 1.0,
}


def test_zero_action_rollout_of_t1_matches_the_paper_world(world):
    states = base.rollout(world, world.initial_state(jnp.asarray(INITIAL_TASKS[0])), jnp.zeros((10, 2)))
    assert states.shape == (11, 4)
    np.testing.assert_allclose(states[-1, 1], 1.5657, atol=2e-4)
    np.testing.assert_allclose(states[-1, 3], 0.5434, atol=1e-4)
    np.testing.assert_allclose(states[-1, 0], 0.0, atol=1e-6)
    # v_t = 0.7 * 0.975^t under friction 0.1 and dt 0.25
    np.testing.assert_allclose(states[:, 3], 0.7 * 0.975 ** np.arange(11), rtol=1e-5)


def test_dynamics_step_by_hand(world):
    state = jnp.array([0.01, 0.2, 1.0, 0.5])
    following = world.dynamics(state, jnp.array([0.4, -1.0]))
    expected = [
        0.01 + 0.25 * 0.5 * math.cos(1.0),
        0.2 + 0.25 * 0.5 * math.sin(1.0),
        1.0 + 0.25 * 0.4 * 0.5,
        0.5 + 0.25 * (-1.0 - 0.05),
    ]
    np.testing.assert_allclose(following, expected, rtol=1e-6)


@pytest.mark.parametrize("name", sorted(EXPECTED_FEATURES))
def test_each_feature_by_hand(name):
    world = HighwayWorld(features=(name,))
    value = world.step_features(STATE, CONTROL, TASK, TIME)
    np.testing.assert_allclose(value, [EXPECTED_FEATURES[name]], rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize(
    "x, expected",
    [(0.0, 0.0), (0.2, -(0.2 - 0.14125)), (-0.3, -(0.3 - 0.14125)), (1.0, -0.39), (-1.0, -0.39)],
)
def test_fence_feature_is_a_capped_crossing(x, expected):
    world = HighwayWorld(features=("dist_fences",))
    state = STATE.at[0].set(x)
    np.testing.assert_allclose(world.step_features(state, CONTROL, TASK, TIME), [expected], rtol=1e-5)


def test_speed_and_control_caps_apply_only_from_above():
    world = HighwayWorld(features=("speed", "control"))
    slow = STATE.at[3].set(0.0)
    values = world.step_features(slow, jnp.array([-2.0, -3.0]), TASK, TIME)
    np.testing.assert_allclose(values, [-(0.8**2), -(4.0 + 9.0)], rtol=1e-6)
    fast = STATE.at[3].set(2.0)
    values = world.step_features(fast, jnp.array([2.0, 2.0]), TASK, TIME)
    np.testing.assert_allclose(values, [-0.25, -(0.81 + 2.25)], rtol=1e-6)


def test_worst_step_values_and_reward_min():
    # The densities' peaks give the worst one-step values of docs/highway.md.
    world = HighwayWorld()
    on_top = jnp.array([0.0, 0.0, math.pi / 2, 0.3])
    task = jnp.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    cars_peak = -1.0 / (2 * math.pi * 0.0375 * 0.16)
    assert abs(2 * cars_peak - highway.WORST_STEP_FEATURES["dist_cars"]) < 0.01
    cones_peak = -1.0 / (2 * math.pi * 0.0375 * 0.32)
    assert abs(2 * cones_peak - highway.WORST_STEP_FEATURES["dist_objects"]) < 0.01
    values = world.step_features(on_top, jnp.zeros(2), task, 0.0)
    # car1 sits at x = -0.13, so only car0 is on top of the ego car
    np.testing.assert_allclose(values[3], 2 * cones_peak, rtol=1e-5)
    assert highway.REWARD_MIN == pytest.approx(-90.68, abs=0.01)


def test_violations_by_hand(world):
    # x = 0.07 (wrong lane, on track), v = 0.95 (overspeed), accel 0.6 (uncomfortable), a cone on top.
    state = jnp.array([0.07, 1.0, math.pi / 2, 0.95])
    task = jnp.array([-1.0, -1.0, 0.08, 1.05, 0.1, -0.5])
    flags = dict(zip(highway.VIOLATIONS, np.asarray(world.step_violations(state, jnp.array([0.0, 0.6]), task, 0.0))))
    assert flags == {
        "offtrack": 0,
        "overspeed": 1,
        "underspeed": 0,
        "uncomfortable": 1,
        "wronglane": 1,
        "collision": 0,
        "crash_objects": 1,
    }
    # Off the track, reversing, steering hard, inside car1 (at (-0.13, 0.85 + 0.125 * 4 = 1.35) at time 4).
    state = jnp.array([-0.16, 1.45, math.pi / 2, -0.2])
    task = jnp.array([0.9, 0.85, -0.16, -1.0, 0.1, -1.0])
    flags = dict(zip(highway.VIOLATIONS, np.asarray(world.step_violations(state, jnp.array([0.31, 0.0]), task, 4.0))))
    assert flags == {
        "offtrack": 1,
        "overspeed": 0,
        "underspeed": 1,
        "uncomfortable": 1,
        "wronglane": 0,
        "collision": 1,  # |dx| = 0.03 < 0.075, |dy| = 0.1 < 0.16
        "crash_objects": 0,
    }


def test_violation_counts_sum_flagged_steps(world):
    states = jnp.zeros((11, 4)).at[:, 3].set(jnp.linspace(0.5, 1.5, 11))  # speed crosses 0.9 at step 4
    controls = jnp.zeros((10, 2))
    task = jnp.array([-2.0, -2.0, -0.16, -2.0, 0.1, -2.0])
    counts = dict(zip(highway.VIOLATIONS, np.asarray(base.violation_counts(world, task, states, controls))))
    assert counts["overspeed"] == 6  # steps 4..9 have v = 0.9, 1.0, ..., 1.4 > 0.9 except exactly 0.9
    assert counts["collision"] == 0 and counts["offtrack"] == 0


def test_grid_counts_raw_and_filtered(world):
    assert len(highway.grid(highway.DEVEL_GRID)) == 1_638_400
    assert len(highway.grid(highway.DEPLOY_GRID)) == 802_816
    devel, deploy = world.devel_tasks(), world.deploy_tasks()
    assert devel.shape == (274_400, 6) and devel.dtype == np.float32
    assert deploy.shape == (91_476, 6)
    assert np.all(highway.start_is_clear(devel.astype(np.float64)))


def test_the_grids_are_made_once_and_shared_read_only(world):
    # A server asks for the candidates on every proposal: made once a process, never per call.
    assert world.devel_tasks() is HighwayWorld().devel_tasks()
    assert world.deploy_tasks() is world.deploy_tasks()
    with pytest.raises(ValueError, match="read-only"):
        world.devel_tasks()[0, 0] = 1.0


def test_filter_on_constructed_tasks():
    clear = [-1.0, -1.0, -0.16, -1.0, 0.1, -1.0]
    cases = {
        "clear": (clear, True),
        "car0 just ahead": ([0.2, -1.0, -0.16, -1.0, 0.1, -1.0], False),
        "car1 beside (other lane)": ([-1.0, 0.0, -0.16, -1.0, 0.1, -1.0], True),
        "cone close in x only": ([-1.0, -1.0, -0.06, -1.5, 0.1, -1.0], False),  # the original's OR
        "cone close in y only": ([-1.0, -1.0, -0.16, 0.1, 0.1, -1.0], False),
        "cone far": ([-1.0, -1.0, -0.16, 0.5, 0.1, -1.0], True),
    }
    tasks = np.array([task for task, _ in cases.values()])
    expected = np.array([keep for _, keep in cases.values()])
    np.testing.assert_array_equal(highway.start_is_clear(tasks), expected)


def test_difficulty_by_hand():
    task = np.array([[1.0, -0.5, -0.16, 2.0, 0.1, -1.0]])
    expected = np.mean([1 / 1.0, 1 / math.hypot(0.13, 0.5), 1 / math.hypot(0.16, 2.0), 1 / math.hypot(0.1, 1.0)])
    np.testing.assert_allclose(highway.difficulty(task), [expected], rtol=1e-9)


def test_feature_sums_equal_a_step_by_step_numpy_loop(world, rng):
    tasks = world.deploy_tasks()[:3]
    controls = rng.normal(scale=0.3, size=(3, 10, 2)).astype(np.float32)
    sums = highway.feature_sums(tasks, controls)
    assert sums.shape == (3, len(FEATURES))
    for b in range(3):
        state = np.asarray(world.initial_state(jnp.asarray(tasks[b])))
        total = np.zeros(len(FEATURES))
        for t in range(10):
            total += np.asarray(world.step_features(jnp.asarray(state), controls[b, t], tasks[b], float(t)))
            state = np.asarray(world.dynamics(jnp.asarray(state), controls[b, t]))
        np.testing.assert_allclose(sums[b], total, rtol=2e-5, atol=1e-5)


def test_world_rejects_unknown_and_duplicate_features():
    with pytest.raises(ValueError, match="unknown feature"):
        HighwayWorld(features=("dist_cars", "jerk"))
    with pytest.raises(ValueError, match="duplicate"):
        HighwayWorld(features=("speed", "speed"))
    with pytest.raises(ValueError, match="already active"):
        HighwayWorld().with_feature("speed")
    assert HighwayWorld().with_feature("bias").features == FEATURES + ("bias",)


def test_world_is_a_hashable_world_protocol_instance():
    from ard_pp.env import World, make_world

    assert isinstance(HighwayWorld(), World)
    assert hash(HighwayWorld()) == hash(make_world("highway"))
    with pytest.raises(ValueError, match="unknown world"):
        make_world("racetrack")


def test_control_guesses_cover_the_comfort_range_and_beyond_the_caps():
    from ard_pp.env.highway import ACCEL_CAP, CONTROL_GUESSES, STEER_CAP

    world = HighwayWorld()
    guesses = world.control_guesses(tuple(CONTROL_GUESSES))
    assert guesses.shape == (len(CONTROL_GUESSES), world.horizon, 2) and np.all(np.isfinite(guesses))
    by_name = dict(zip(CONTROL_GUESSES, guesses))
    # The far-out starts exist because the control feature stops penalising beyond its caps.
    assert by_name["u_turn"][:, 0].max() > STEER_CAP and by_name["sharp_merge_left"][:, 0].max() > STEER_CAP
    assert by_name["sprint"][:, 1].max() > ACCEL_CAP
    assert np.abs(by_name["merge_left"]).max() < STEER_CAP
