"""Evidence bookkeeping with real planning: caching per environment, modes, the simulated designer,
feature augmentation against brute force, and bad input leaving the evidence as it was."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ard_pp.env.highway import INITIAL_TASKS, HighwayWorld, feature_sums
from ard_pp.evidence import add_feature, environment_set, new_evidence, observe, plan_normalisers, simulated_proxy
from ard_pp.infer import SMCConfig, infer
from ard_pp.model import ModelConfig, log_likelihood

T1, T2 = INITIAL_TASKS


@pytest.fixture(scope="module")
def small_model():
    return ModelConfig(beta=1.0, prior_low=-3.0, prior_high=3.0, num_normalisers=8, mode="joint")


@pytest.fixture(scope="module")
def one_feature(small_model, fast_planner):
    """Joint-mode evidence over one feature (dist_lanes): proxies on T1, then on {T1, T2}."""
    evidence = new_evidence(jax.random.key(0), HighwayWorld(features=("dist_lanes",)), small_model, fast_planner)
    evidence = observe(evidence, [1.0], environment_set(evidence, [T1]))
    return observe(evidence, [2.0], environment_set(evidence, [T2]))


def test_joint_mode_accumulates_environments_and_plans_each_once(one_feature):
    assert one_feature.num_observations == 2
    assert one_feature.observations[0].tasks.shape == (1, 6)
    np.testing.assert_array_equal(one_feature.observations[1].tasks, INITIAL_TASKS)
    assert len(one_feature.normaliser_features) == 2  # T1 and T2, each planned once
    assert all(block.shape == (8, 1) for block in one_feature.normaliser_features.values())
    # Re-planning known environments is a no-op.
    assert plan_normalisers(one_feature, INITIAL_TASKS) is one_feature


def test_independent_mode_uses_only_the_new_environment(small_model, fast_planner):
    import dataclasses

    model = dataclasses.replace(small_model, mode="independent")
    evidence = new_evidence(jax.random.key(0), HighwayWorld(features=("dist_lanes",)), model, fast_planner)
    evidence = observe(evidence, [1.0], environment_set(evidence, [T1]))
    np.testing.assert_array_equal(environment_set(evidence, [T2]), T2[None])


def test_data_reduces_observations_to_mean_feature_sums(one_feature):
    data = one_feature.data()
    assert data.proxy_features.shape == (2, 1) and data.normaliser_features.shape == (2, 1, 8)  # (N, F, K)
    second = one_feature.observations[1]
    np.testing.assert_allclose(data.proxy_features[1], second.proxy_features.mean(axis=0), rtol=1e-6)


def test_feature_augmentation_rescores_old_trajectories_and_matches_brute_force(one_feature, small_model):
    augmented = add_feature(jax.random.key(5), one_feature, "speed")
    assert augmented.world.features == ("dist_lanes", "speed")
    assert augmented.normaliser_log_weights.shape == (8, 2)
    assert len(augmented.normaliser_features) == 2
    for old, new in zip(one_feature.observations, augmented.observations):
        np.testing.assert_allclose(new.proxy_features[:, 0], old.proxy_features[:, 0], rtol=1e-5)
        rescored = feature_sums(new.tasks, old.proxy_controls, world=HighwayWorld(features=("speed",)))
        np.testing.assert_allclose(new.proxy_features[:, 1:], rescored, rtol=1e-5)
        assert new.proxy_weights[-1] == 0.0
    # The posterior over the two features against a brute-force grid.
    data = augmented.data()
    grid = np.linspace(-3, 3, 301)
    points = np.stack(np.meshgrid(grid, grid, indexing="ij"), -1).reshape(-1, 2)
    log_p = np.asarray(jax.vmap(lambda t: log_likelihood(t, data, small_model.beta))(jnp.asarray(points)), np.float64)
    p = np.exp(log_p - log_p.max())
    p /= p.sum()
    mean = p @ points
    sd = np.sqrt(p @ (points - mean) ** 2)
    posterior = infer(
        "smc", jax.random.key(1), data, small_model, augmented.world.features, SMCConfig(num_particles=4000)
    )
    np.testing.assert_array_less(np.abs(posterior.mean() - mean), 4 * sd / np.sqrt(1000) + 0.03)


def test_simulated_designer_draws_a_normaliser_and_prefers_good_ones(one_feature):
    proxy = simulated_proxy(jax.random.key(3), one_feature, INITIAL_TASKS, np.array([1.25]), beta=0.1)
    assert any(np.allclose(proxy, np.exp(row), rtol=1e-6) for row in one_feature.normaliser_log_weights)
    # With a very rational designer the draw is a best normaliser under w* (ties are possible: with
    # one feature every positive weight plans nearly the same trajectory).
    rewards = one_feature.normaliser_features_on(INITIAL_TASKS) @ np.array([1.25])
    for seed in range(3):
        sharp = simulated_proxy(jax.random.key(seed), one_feature, INITIAL_TASKS, np.array([1.25]), beta=1e4)
        index = int(np.argmin(np.abs(np.exp(one_feature.normaliser_log_weights[:, 0]) - sharp[0])))
        assert rewards[index] >= rewards.max() - 1e-3


@pytest.mark.parametrize(
    "proxy, tasks, message",
    [
        ([1.0, 2.0], [T1], "one weight per feature"),
        ([0.0], [T1], "must be positive"),
        ([-1.0], [T1], "must be positive"),
        ([np.nan], [T1], "must be finite"),
        ([np.inf], [T1], "must be finite"),
        ([1.0], [], "environment set is empty"),
        ([1.0], [[0.0] * 5], "environments must have shape"),
        ([1.0], [[np.nan] * 6], "non-finite"),
    ],
)
def test_bad_observations_raise_and_leave_the_evidence_intact(one_feature, proxy, tasks, message):
    before = one_feature.num_observations, dict(one_feature.normaliser_features)
    with pytest.raises(ValueError, match=message):
        observe(one_feature, proxy, tasks)
    assert (one_feature.num_observations, dict(one_feature.normaliser_features)) == before
