"""`highway-bounded`: the highway with its nominal control limits enforced smoothly in the dynamics."""

import jax
import jax.numpy as jnp
import numpy as np

from ard_pp.env import make_world, true_weight_vector
from ard_pp.env.highway_bounded import BRAKE_LIMIT, STEER_LIMIT, THROTTLE_LIMIT, applied_control
from ard_pp.plan import plan_trajectories


def test_applied_controls_stay_within_the_limits_and_are_smooth():
    raw = jnp.array([[11.5, 15.0], [-3.0, -2.0], [0.01, 0.01], [0.0, 0.0]])
    applied = np.asarray(jax.vmap(applied_control)(raw))
    assert np.all(np.abs(applied[:, 0]) <= STEER_LIMIT)
    assert np.all((applied[:, 1] <= THROTTLE_LIMIT) & (applied[:, 1] >= -BRAKE_LIMIT))
    np.testing.assert_allclose(applied[2], [0.01, 0.01], rtol=1e-3)  # identity near zero
    gradient = jax.grad(lambda u: applied_control(u).sum())(jnp.array([0.0, 0.0]))
    np.testing.assert_allclose(gradient, [1.0, 1.0])


def test_the_bounded_world_is_the_highway_but_for_the_limits(fast_planner):
    bounded, plain = make_world("highway-bounded"), make_world("highway")
    assert bounded.name == "highway-bounded" and bounded != plain
    assert bounded.features == plain.features and bounded.task_dim == plain.task_dim
    assert bounded.with_feature("bias").name == "highway-bounded"
    tasks = bounded.initial_tasks()
    weights = np.tile(true_weight_vector(bounded), (len(tasks), 1))
    plans = plan_trajectories(weights, tasks, fast_planner, bounded)
    assert np.all(plans.violations["uncomfortable"] == 0)  # the applied controls are always comfortable
    # Same start, same other cars: a zero control sequence behaves identically in both worlds.
    zeros = np.zeros((len(tasks), 10, 2), np.float32)
    np.testing.assert_allclose(bounded.rescore(tasks, zeros), plain.rescore(tasks, zeros), rtol=1e-6)
