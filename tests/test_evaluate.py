"""Evaluation: regret of w* is zero, of a bad reward positive; violations; the edge-case ratio."""

import numpy as np
import pytest

from ard_pp.env.highway import FEATURES, TRUE_WEIGHTS, HighwayWorld
from ard_pp.evaluate import build_deploy_reference, deploy_sample, edge_case_ratio, evaluate_weights, true_weights_for
from ard_pp.plan import plan_trajectories


@pytest.fixture(scope="module")
def reference(fast_planner):
    return build_deploy_reference(HighwayWorld(), fast_planner, num_tasks=24)


def test_deploy_sample_is_fixed_and_without_replacement():
    first, second = deploy_sample(HighwayWorld(), 500), deploy_sample(HighwayWorld(), 500)
    np.testing.assert_array_equal(first, second)
    assert len(np.unique(first, axis=0)) == 500
    with pytest.raises(ValueError, match="num_tasks must be in"):
        deploy_sample(HighwayWorld(), 0)


def test_regret_of_the_true_weights_is_zero(reference, fast_planner):
    evaluation = evaluate_weights(TRUE_WEIGHTS[None], reference, HighwayWorld(), fast_planner)
    np.testing.assert_allclose(evaluation.regret, 0.0, atol=1e-5)


def test_regret_of_a_bad_reward_is_positive(reference, fast_planner):
    reckless = np.array([1e-3, 1e-3, 1e-3, 1e-3, 5.0, 1e-3], np.float32)  # speed is all that matters
    evaluation = evaluate_weights(np.stack([TRUE_WEIGHTS, reckless]), reference, HighwayWorld(), fast_planner)
    assert evaluation.regret.shape == (2, 24)
    assert evaluation.regret[1].mean() > 0.01
    assert evaluation.mean_regret == pytest.approx(evaluation.regret.mean())
    # Regret is relative to the w*-optimal plan: the denominator is R* - R_min > 0.
    assert np.all(reference.true_rewards > reference.reward_min)


def test_violations_are_the_mean_counts_of_the_plans(reference, fast_planner):
    evaluation = evaluate_weights(TRUE_WEIGHTS[None], reference, HighwayWorld(), fast_planner)
    plans = plan_trajectories(np.tile(TRUE_WEIGHTS, (24, 1)), reference.tasks, fast_planner)
    for name, counts in plans.violations.items():
        assert evaluation.violations[name] == pytest.approx(counts.mean())
        np.testing.assert_array_equal(reference.true_violations[name], counts)


def test_edge_case_ratio(reference, fast_planner):
    world = HighwayWorld()
    reckless = np.array([[1e-3, 1e-3, 1e-3, 1e-3, 5.0, 1e-3]], np.float32)
    deploy = evaluate_weights(reckless, reference, world, fast_planner)
    task = reference.tasks[int(np.argmax(deploy.regret[0]))]
    ratio = edge_case_ratio(reckless, task, deploy, world, fast_planner)
    assert ratio == pytest.approx(deploy.regret[0].max() / deploy.mean_regret, rel=1e-4)
    assert ratio >= 1.0


def test_true_weights_are_zero_on_added_features():
    world = HighwayWorld().with_feature("bias")
    weights = true_weights_for(world)
    np.testing.assert_array_equal(weights[: len(FEATURES)], TRUE_WEIGHTS)
    assert weights[-1] == 0.0
