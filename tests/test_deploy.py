"""Deployment objectives (ard_pp.deploy, docs/deploy.md): Lavaland's exact solvers against brute force
over all 5^6 action sequences on 4 x 4 maps (every baseline: optimum, none, designer), the worst case
avoiding lava the mean walks into, the generic best-of-samples fallback, the highway's ascent, and
parameter validation.

Numbers: weights are float32, returns and objective values float64 (`sample_returns`). With weights
on a grid of eighths, or exp(normal) draws, every return is exact in float64, so hard objectives are
compared with ==; the soft minima (logs and exponentials summed in another order) to 1e-12.
"""

import dataclasses
import itertools

import numpy as np
import pytest

from ard_pp import deploy
from ard_pp.deploy import DeployObjective, best_of_samples, plan_deployment, sample_returns
from ard_pp.env import lavaland as lv
from ard_pp.env.base import plans_objectives
from ard_pp.env.lavaland import LavalandWorld
from ard_pp.env.lavaland_deploy import cell_feature_table
from ard_pp.errors import InvalidInputError

SMALL = LavalandWorld(features=lv.ALL_FEATURES, size=4, horizon=6)
TRAJECTORY_OBJECTIVES = [
    DeployObjective("mean"),
    DeployObjective("worst_case"),
    DeployObjective("worst_case", baseline="none"),
    DeployObjective("broil", broil_lambda=0.0, cvar_alpha=0.25),
    DeployObjective("broil", broil_lambda=0.3, cvar_alpha=0.3),
    DeployObjective("broil", broil_lambda=1.0),
]
SOFT_OBJECTIVES = [
    DeployObjective("soft_worst_case", temperature=0.5),
    DeployObjective("soft_worst_case", temperature=3.0),
]
STEPWISE_OBJECTIVES = [DeployObjective("worst_case_stepwise"), DeployObjective("worst_case_stepwise", baseline="none")]
# φ̄₀ of the designer baseline: a mean of walks' feature sums (thirds: b = W·φ̄₀ is not exact in binary).
REFERENCE = (7 / 3, -2.0, -4 / 3, 0.0, -1 / 3)
DESIGNER_OBJECTIVES = [
    DeployObjective(kind, baseline="designer", baseline_features=REFERENCE, **settings)  # type: ignore[arg-type]
    for kind, settings in (
        ("mean", {}),
        ("worst_case", {}),
        ("broil", {"broil_lambda": 0.0, "cvar_alpha": 0.25}),
        ("broil", {"broil_lambda": 0.5, "cvar_alpha": 0.3}),
        ("worst_case_stepwise", {}),
    )
]
DESIGNER_SOFT_OBJECTIVES = [
    DeployObjective("soft_worst_case", baseline="designer", baseline_features=REFERENCE, temperature=0.5),
    DeployObjective("soft_worst_case_stepwise", baseline="designer", baseline_features=REFERENCE, temperature=0.7),
]


class BruteForce:
    """Every action sequence of a map: its cells entered (N, H) and per-step features (N, H, F)."""

    def __init__(self, world: LavalandWorld, task: np.ndarray) -> None:
        size = world.size
        self.actions = np.array(list(itertools.product(range(5), repeat=world.horizon)))  # lexicographic
        row, col = np.full(len(self.actions), int(task[size * size])), np.full(len(self.actions), int(task[-1]))
        cells = []
        for t in range(world.horizon):
            row = np.clip(row + lv.MOVES[self.actions[:, t], 0], 0, size - 1)
            col = np.clip(col + lv.MOVES[self.actions[:, t], 1], 0, size - 1)
            cells.append(row * size + col)
        self.cells = np.stack(cells, axis=1)
        self.codes = np.rint(task[: size * size]).astype(int)
        self.step_features = cell_feature_table(world, self.codes)[self.cells]  # (N, H, F)
        self.features = self.step_features.sum(axis=1)

    def index_of(self, controls: np.ndarray) -> int:
        return int(np.flatnonzero((self.actions == controls[:, 0].astype(int)).all(axis=1))[0])

    def baselines(self, objective: DeployObjective, samples: np.ndarray) -> np.ndarray:
        if objective.baseline == "optimum":
            return sample_returns(self.features, samples).max(axis=0)
        if objective.baseline == "designer":
            return sample_returns(np.array([objective.baseline_features]), samples)[0]
        return np.zeros(len(samples))

    def trajectory_best(self, objective: DeployObjective, samples: np.ndarray) -> tuple[float, np.ndarray]:
        returns = sample_returns(self.features, samples)
        baselines = self.baselines(objective, samples)
        return float(deploy.trajectory_values(objective, returns, baselines).max()), baselines

    def trajectory_all(self, objective: DeployObjective, samples: np.ndarray) -> np.ndarray:
        return deploy.trajectory_values(
            objective, sample_returns(self.features, samples), self.baselines(objective, samples)
        )

    def stepwise_values(self, objective: DeployObjective, samples: np.ndarray) -> np.ndarray:
        baselines = self.baselines(objective, samples)
        step_returns = sample_returns(self.step_features.reshape(-1, samples.shape[1]), samples)
        return deploy.stepwise_values(objective, step_returns.reshape(len(self.actions), -1, len(samples)), baselines)


def tie_map() -> np.ndarray:
    """Start (0, 0), target (1, 1), dirt at (0, 1), grass at (1, 0), lava around: the two shortest walks
    reach the target through dirt or through grass, which tie when the two weigh the same."""
    codes = np.full((4, 4), float(lv.LAVA))
    codes[0, 0], codes[0, 1], codes[1, 0], codes[1, 1], codes[2, 2] = lv.DIRT, lv.DIRT, lv.GRASS, lv.TARGET, lv.GRASS
    return np.concatenate([codes.reshape(-1), [0, 0]]).astype(np.float32)


@pytest.fixture(scope="module")
def cases():
    """(map, samples, brute force): 3 maps x (eighths, exp(normal) floats, eighths with tied features)."""
    maps = lv.generate_maps(np.array([6, 7, 17]), size=4, allow_lava=True)  # 2-3 lava cells, dirt and grass
    maps = np.concatenate([maps, tie_map()[None]])
    rng = np.random.default_rng(0)
    out = []
    for task in maps:
        forced = BruteForce(SMALL, task)
        eighths = (rng.integers(1, 9, size=(5, len(SMALL.features))) / 8).astype(np.float32)
        normal = np.exp(rng.normal(0, 1.0, size=(7, len(SMALL.features)))).astype(np.float32)
        # Dirt and grass cost the same under every sample: walks with different feature sums tie in
        # every sample's return, so the search's dominance pruning must keep one of them.
        tied = eighths.copy()
        tied[:, 2] = tied[:, 1]
        out += [(task, eighths, forced), (task, normal, forced), (task, tied, forced)]
    return out


def attains(plan: deploy.DeployPlan, forced: BruteForce, samples: np.ndarray) -> np.ndarray:
    """The returns (S,) of the plan's actions, rescored from the brute-force table."""
    index = forced.index_of(plan.controls)
    np.testing.assert_array_equal(plan.features, forced.features[index])
    return sample_returns(forced.features[index : index + 1], samples)[0]


@pytest.mark.parametrize("objective", TRAJECTORY_OBJECTIVES, ids=lambda o: f"{o.kind}-{o.baseline}-{o.broil_lambda}")
def test_exact_trajectory_objectives_equal_brute_force(cases, objective):
    assert plans_objectives(SMALL)
    for task, samples, forced in cases:
        assert deploy.returns_are_exact(samples, SMALL.horizon)
        best, baselines = forced.trajectory_best(objective, samples)
        plan = plan_deployment(SMALL, objective, samples, task)
        assert plan.solver == "exact"
        np.testing.assert_array_equal(plan.baselines, baselines)
        assert plan.value == best
        returns = attains(plan, forced, samples)
        assert float(deploy.trajectory_values(objective, returns[None], baselines)[0]) == best


@pytest.mark.parametrize("objective", SOFT_OBJECTIVES, ids=lambda o: f"tau-{o.temperature}")
def test_exact_soft_worst_case_equals_brute_force(cases, objective):
    for task, samples, forced in cases:
        best, baselines = forced.trajectory_best(objective, samples)
        plan = plan_deployment(SMALL, objective, samples, task)
        assert plan.value == pytest.approx(best, rel=1e-12, abs=1e-12)
        returns = attains(plan, forced, samples)
        assert float(deploy.trajectory_values(objective, returns[None], baselines)[0]) == plan.value


@pytest.mark.parametrize("objective", STEPWISE_OBJECTIVES, ids=lambda o: o.baseline)
def test_exact_stepwise_worst_case_equals_brute_force(cases, objective):
    for task, samples, forced in cases:
        values = forced.stepwise_values(objective, samples)
        plan = plan_deployment(SMALL, objective, samples, task)
        assert plan.value == values.max()
        assert values[forced.index_of(plan.controls)] == plan.value


def test_soft_stepwise_worst_case_equals_brute_force(cases):
    objective = DeployObjective("soft_worst_case_stepwise", temperature=0.7)
    for task, samples, forced in cases:
        values = forced.stepwise_values(objective, samples)
        plan = plan_deployment(SMALL, objective, samples, task)
        assert plan.value == pytest.approx(values.max(), rel=1e-12, abs=1e-12)
        assert values[forced.index_of(plan.controls)] == pytest.approx(plan.value, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("objective", DESIGNER_OBJECTIVES, ids=lambda o: f"{o.kind}-{o.broil_lambda}")
def test_designer_baseline_equals_brute_force(cases, objective):
    # b_s = W_s·φ̄₀ is constant per sample, so the search's bound (each sample's best continuation)
    # and the step-wise DP (b_s / H per step) stay exact: the same value as the best of all 5^6 walks.
    for task, samples, forced in cases:
        baselines = forced.baselines(objective, samples)
        values = (
            forced.stepwise_values(objective, samples)
            if objective.stepwise
            else forced.trajectory_all(objective, samples)
        )
        plan = plan_deployment(SMALL, objective, samples, task)
        np.testing.assert_array_equal(plan.baselines, baselines)
        assert plan.value == values.max()
        assert values[forced.index_of(plan.controls)] == plan.value
        # Given to plan_deployment instead of held by the objective: the same plan.
        template = DeployObjective(objective.kind, "designer", broil_lambda=objective.broil_lambda,
                                   cvar_alpha=objective.cvar_alpha)  # fmt: skip
        again = plan_deployment(SMALL, template, samples, task, baseline_features=np.array(REFERENCE))
        np.testing.assert_array_equal(again.controls, plan.controls)
        assert again.value == plan.value


@pytest.mark.parametrize("objective", DESIGNER_SOFT_OBJECTIVES, ids=lambda o: o.kind)
def test_designer_baseline_soft_objectives_equal_brute_force(cases, objective):
    for task, samples, forced in cases:
        values = (
            forced.stepwise_values(objective, samples)
            if objective.stepwise
            else forced.trajectory_all(objective, samples)
        )
        plan = plan_deployment(SMALL, objective, samples, task)
        assert plan.value == pytest.approx(values.max(), rel=1e-12, abs=1e-12)
        assert values[forced.index_of(plan.controls)] == pytest.approx(plan.value, rel=1e-12, abs=1e-12)


def test_designer_baseline_avoids_lava_where_minimax_regret_walks_in():
    # The lava map: the direct walk (lava once, 5 steps on the target, Φ = [5, 0, 0, -1]) or the dirt
    # detour (Φ = [3, -3, 0, 0]), which is what the designer approved on lava-free maps (φ̄₀). One
    # sample rates lava nearly free, one at 3: against each sample's own optimum the lava-free
    # sample's regret for the detour (2.29) outweighs the other's for lava (0.7), so minimax regret
    # walks on lava; against the approved behaviour the detour costs no sample anything.
    world = LavalandWorld(size=4, horizon=6)
    samples = np.array([[1.0, 0.1, 0.4, 0.01], [1.0, 0.1, 0.4, 3.0]], dtype=np.float32)
    task, approved = lava_map(), np.array([3.0, -3.0, 0.0, 0.0])
    optimum = plan_deployment(world, DeployObjective("worst_case"), samples, task)
    designer = DeployObjective("worst_case", baseline="designer")
    relative = plan_deployment(world, designer, samples, task, baseline_features=approved)
    assert optimum.violations["lava"] == 1
    assert relative.violations["lava"] == 0 and relative.value == 0.0
    np.testing.assert_array_equal(relative.features, approved)
    # The baseline is constant in the walk: the mean's plan is the same under every baseline.
    mean_optimum = plan_deployment(world, DeployObjective("mean"), samples, task)
    mean_designer = plan_deployment(
        world, DeployObjective("mean", "designer"), samples, task, baseline_features=approved
    )
    np.testing.assert_array_equal(mean_optimum.controls, mean_designer.controls)


def test_designer_baseline_features_are_checked():
    task, world = lava_map(), LavalandWorld(size=4, horizon=6)
    samples = np.ones((2, 4), np.float32)
    designer = DeployObjective("worst_case", baseline="designer")
    for objective, features in (
        (designer, None),  # required
        (designer, np.zeros(5)),  # shape (F,)
        (designer, np.zeros((1, 4))),
        (designer, [0.0, np.nan, 0.0, 0.0]),  # finite
        (DeployObjective("worst_case"), np.zeros(4)),  # only for the designer baseline
        (DeployObjective("worst_case", "designer", baseline_features=(0.0,) * 5), None),
    ):
        with pytest.raises(InvalidInputError) as error:
            plan_deployment(world, objective, samples, task, baseline_features=features)
        assert error.value.field == "baseline_features"
    for settings in ({"baseline_features": (0.0, float("inf"))}, {"baseline": "none", "baseline_features": (0.0,)}):
        with pytest.raises(InvalidInputError) as error:
            DeployObjective("worst_case", **settings)  # type: ignore[arg-type]
        assert error.value.field == "baseline_features"
    with pytest.raises(InvalidInputError) as error:
        best_of_samples(world, designer, samples, task)
    assert error.value.field == "baseline_features"


def test_designer_scale_takes_the_largest_sample_out_of_charge():
    # On the lava map, against an approved behaviour that reached the target sooner than either walk
    # here (φ̄₀ = [4, -1, 0, 0]), every sample loses something. Sample A rates lava cheap and has
    # e^10 times B's weights: unscaled, its loss on the dirt detour decides the worst case and the
    # plan walks on lava; in units of each sample's return of φ̄₀, B's fear of lava counts as much.
    world = LavalandWorld(size=4, horizon=6)
    lava_blind = np.array([1.0, 0.1, 0.4, 0.01]) * np.exp(10.0)
    samples = np.array([lava_blind, [1.0, 0.1, 0.4, 3.0]], dtype=np.float32)
    task, approved = lava_map(), np.array([4.0, -1.0, 0.0, 0.0])
    raw = DeployObjective("worst_case", baseline="designer")
    scaled = DeployObjective("worst_case", baseline="designer", scale="designer")
    assert plan_deployment(world, raw, samples, task, baseline_features=approved).violations["lava"] == 1
    plan = plan_deployment(world, scaled, samples, task, baseline_features=approved)
    assert plan.violations == {"lava": 0, "missed_target": 0}
    # Each sample's own scale no longer matters, and the option is the samples divided by |W_s|·|φ̄₀|.
    rescaled = samples * np.array([[1e3], [1e-2]], dtype=np.float32)
    again = plan_deployment(world, scaled, rescaled, task, baseline_features=approved)
    np.testing.assert_array_equal(again.controls, plan.controls)
    units = np.abs(samples.astype(np.float64)) @ np.abs(approved)
    by_hand = plan_deployment(world, raw, samples / units[:, None], task, baseline_features=approved)
    np.testing.assert_array_equal(by_hand.controls, plan.controls)
    assert by_hand.value == pytest.approx(plan.value, rel=1e-6)
    # The scale needs φ̄₀ whatever the baseline, and a nonzero unit for every sample.
    optimum_scaled = DeployObjective("worst_case", scale="designer")
    assert plan_deployment(world, optimum_scaled, samples, task, baseline_features=approved).solver == "exact"
    for features in (None, np.zeros(4)):
        with pytest.raises(InvalidInputError) as error:
            plan_deployment(world, optimum_scaled, samples, task, baseline_features=features)
        assert error.value.field == "baseline_features"
    with pytest.raises(InvalidInputError) as error:
        DeployObjective("worst_case", scale="unit")  # type: ignore[arg-type]
    assert error.value.field == "scale"
    with pytest.raises(InvalidInputError) as error:  # a unit so small that the scaled weights overflow float32
        deploy.designer_scaled(np.array([[1e-30, 1e-30, 1e-30, 1e30]], np.float32), np.array([1e-15, 0.0, 0.0, 0.0]))
    assert error.value.field == "baseline_features"


def test_designer_features_average_the_proxies_plans():
    from ard_pp.evidence import Observation

    first = Observation(np.ones(2, np.float32), np.zeros((2, 3)), np.array([[1.0, 2.0], [3.0, 4.0]]), np.zeros(0))
    second = Observation(np.ones(2, np.float32), np.zeros((1, 3)), np.array([[5.0, -3.0]]), np.zeros(0))
    np.testing.assert_array_equal(deploy.designer_features([first, second]), [3.0, 1.0])
    with pytest.raises(InvalidInputError) as error:
        deploy.designer_features([])
    assert error.value.field == "baseline_features"


def test_stepwise_is_no_better_than_trajectory_wise(cases):
    # Σ_t min_s ≤ min_s Σ_t: the step-wise worst case is the more pessimistic value of any walk.
    for task, samples, _ in cases:
        stepwise = plan_deployment(SMALL, DeployObjective("worst_case_stepwise"), samples, task)
        trajectory = plan_deployment(SMALL, DeployObjective("worst_case"), samples, task)
        assert stepwise.value <= trajectory.value + 1e-12


def test_map_plans_the_sample_with_the_largest_log_posterior(cases):
    task, samples, forced = cases[1]
    log_posterior = np.arange(len(samples), dtype=np.float64)[::-1] * 0.0
    log_posterior[3] = 1.0
    plan = plan_deployment(SMALL, DeployObjective("map"), samples, task, log_posterior=log_posterior)
    returns = sample_returns(forced.features, samples[3:4])[:, 0]
    assert plan.value == 0.0  # regret-relative: the MAP sample's own optimum
    assert attains(plan, forced, samples[3:4])[0] == returns.max()
    with pytest.raises(InvalidInputError) as error:
        plan_deployment(SMALL, DeployObjective("map"), samples, task)
    assert error.value.field == "log_posterior"


def lava_map() -> np.ndarray:
    """4 x 4 dirt, start (0, 0), target (0, 2), lava (0, 1) between them: the direct walk steps on
    lava once and reaches the target in 2 steps; the detour around it takes 4 steps of dirt."""
    codes = np.zeros((4, 4))
    codes[0, 1], codes[0, 2] = lv.LAVA, lv.TARGET
    return np.concatenate([codes.reshape(-1), [0, 0]]).astype(np.float32)


def test_worst_case_avoids_lava_that_the_mean_walks_into():
    # IRD's story: lava never appeared in the designer's maps, so its weight's posterior is wide:
    # most samples say lava costs little, one says it costs a lot. Target 1, dirt 0.1, grass 0.4.
    world = LavalandWorld(size=4, horizon=6)
    lava_weights = np.array([0.01, 0.05, 0.1, 0.2, 8.0])
    samples = np.stack([np.ones(5), np.full(5, 0.1), np.full(5, 0.4), lava_weights], axis=1).astype(np.float32)
    task = lava_map()
    mean = plan_deployment(world, DeployObjective("mean"), samples, task)
    worst = plan_deployment(world, DeployObjective("worst_case"), samples, task)
    broil = plan_deployment(world, DeployObjective("broil", broil_lambda=0.0, cvar_alpha=0.2), samples, task)
    soft = plan_deployment(world, DeployObjective("soft_worst_case", temperature=0.1), samples, task)
    stepwise = plan_deployment(world, DeployObjective("worst_case_stepwise"), samples, task)
    assert mean.violations["lava"] == 1 and mean.violations["missed_target"] == 0
    for robust in (worst, broil, soft, stepwise):
        assert robust.violations == {"lava": 0, "missed_target": 0}
    # The mean walk: lava, then 5 steps on the target; the detour: 3 dirt, then 3 on the target.
    np.testing.assert_array_equal(mean.features, [5, 0, 0, -1])
    np.testing.assert_array_equal(worst.features, [3, -3, 0, 0])


def test_fallback_is_never_worse_than_the_means_plan_nor_better_than_exact(cases):
    for task, samples, _ in cases:
        mean_weights = samples.mean(axis=0, keepdims=True)
        for objective in TRAJECTORY_OBJECTIVES + SOFT_OBJECTIVES + DESIGNER_OBJECTIVES[:4]:
            fallback = best_of_samples(SMALL, objective, samples, task)
            exact = plan_deployment(SMALL, objective, samples, task)
            mean_plan = best_of_samples(SMALL, dataclasses.replace(objective, kind="mean"), mean_weights, task)
            mean_value = deploy.trajectory_values(
                objective, sample_returns(mean_plan.features[None], samples), fallback.baselines
            )[0]
            assert fallback.solver == "best_of_samples"
            assert fallback.value >= mean_value
            assert fallback.value <= exact.value + 1e-9
            if objective.baseline == "designer":  # a constant b: the same as the exact solver's
                np.testing.assert_array_equal(fallback.baselines, exact.baselines)


def test_fallback_refuses_stepwise_objectives(cases):
    task, samples, _ = cases[0]
    with pytest.raises(InvalidInputError) as error:
        best_of_samples(SMALL, DeployObjective("worst_case_stepwise"), samples, task)
    assert error.value.field == "kind"


def test_objective_formulas_on_hand_values():
    returns = np.array([[3.0, -1.0, 2.0, 0.0]])
    baselines = np.array([1.0, 0.0, 0.0, 0.0])
    r = returns[0] - baselines  # [2, -1, 2, 0]
    value = deploy.trajectory_values
    assert value(DeployObjective("worst_case"), returns, baselines)[0] == -1.0
    assert value(DeployObjective("mean"), returns, baselines)[0] == 0.75
    soft = value(DeployObjective("soft_worst_case", temperature=0.5), returns, baselines)[0]
    assert soft == pytest.approx(-0.5 * np.log(np.sum(np.exp(-r / 0.5))), rel=1e-14)
    # CVaR against its variational form max_σ σ − (1/(αS)) Σ (σ − r)_+ (the max sits at some r_s).
    for alpha in (0.1, 0.25, 0.3, 0.5, 0.9):
        variational = max(sigma - np.sum(np.maximum(sigma - r, 0.0)) / (alpha * len(r)) for sigma in r)
        assert deploy.cvar(r[None], alpha)[0] == pytest.approx(variational, rel=1e-12, abs=1e-12)
        broil = value(DeployObjective("broil", broil_lambda=0.4, cvar_alpha=alpha), returns, baselines)[0]
        assert broil == pytest.approx(0.4 * 0.75 + 0.6 * variational, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize(
    ("settings", "field"),
    [
        ({"kind": "robust"}, "kind"),
        ({"baseline": "regret"}, "baseline"),
        ({"temperature": 0.0}, "temperature"),
        ({"temperature": -1.0}, "temperature"),
        ({"temperature": float("nan")}, "temperature"),
        ({"temperature": float("inf")}, "temperature"),
        ({"broil_lambda": -0.1}, "broil_lambda"),
        ({"broil_lambda": 1.5}, "broil_lambda"),
        ({"broil_lambda": float("nan")}, "broil_lambda"),
        ({"cvar_alpha": 0.0}, "cvar_alpha"),
        ({"cvar_alpha": 1.0}, "cvar_alpha"),
    ],
)
def test_invalid_objectives_are_refused_naming_the_field(settings, field):
    with pytest.raises(InvalidInputError) as error:
        DeployObjective(**settings)
    assert error.value.field == field


def test_sample_counts_and_shapes_are_checked():
    task = lava_map()
    world = LavalandWorld(size=4, horizon=6)
    for bad in (np.ones((0, 4)), np.ones((deploy.MAX_SAMPLES + 1, 4)), np.ones((3, 5)), np.full((2, 4), np.nan)):
        with pytest.raises(InvalidInputError) as error:
            plan_deployment(world, DeployObjective("worst_case"), bad, task)
        assert error.value.field == "weights_samples"
    with pytest.raises(InvalidInputError) as error:
        plan_deployment(world, DeployObjective("map"), np.ones((3, 4)), task, log_posterior=[0.0, 1.0])
    assert error.value.field == "log_posterior"
    assert len(deploy.check_samples(world, np.ones((deploy.MAX_SAMPLES, 4)))) == deploy.MAX_SAMPLES


def test_map_sample_comes_from_the_models_log_posterior(cases):
    import jax.numpy as jnp

    from ard_pp.model import ModelConfig, ObservationData, log_posterior

    task, samples, _ = cases[1]
    rng = np.random.default_rng(3)
    num_features = samples.shape[1]
    data = ObservationData(
        jnp.asarray(rng.normal(size=(2, num_features)), jnp.float32),
        jnp.asarray(rng.normal(size=(2, num_features, 8)), jnp.float32),
        jnp.ones(2, jnp.float32),
    )
    config = ModelConfig(beta=1.0, num_normalisers=8)
    values = deploy.log_posterior_of(samples, data, config)
    one_by_one = [float(log_posterior(jnp.log(jnp.asarray(w)), data, config)) for w in samples]
    np.testing.assert_allclose(values, one_by_one, rtol=1e-6)
    best = int(np.argmax(values))
    plan = plan_deployment(SMALL, DeployObjective("map"), samples, task, log_posterior=values)
    alone = plan_deployment(SMALL, DeployObjective("mean"), samples[best : best + 1], task)
    np.testing.assert_array_equal(plan.controls, alone.controls)
    assert plan.value == alone.value == 0.0


def test_branch_and_bound_keeps_the_optimum_on_full_size_maps():
    # 10 x 10, H = 20: no brute force, but the search without its bound (dominance pruning alone,
    # exact by the argument of docs/deploy.md) must reach the same value.
    from ard_pp.env import lavaland_deploy as ld

    world = LavalandWorld(features=lv.ALL_FEATURES)
    rng = np.random.default_rng(7)
    objectives = [DeployObjective("worst_case"), DeployObjective("broil", broil_lambda=0.2, cvar_alpha=0.25)]
    for task in world.deploy_tasks()[3:5]:
        samples = (np.rint(np.exp(rng.normal(0, 1.5, size=(6, 5))) * 8) / 8 + 0.125).astype(np.float32)
        codes, start = ld.decode_task(world, task)
        phi, moves = ld.cell_feature_table(world, codes), ld.next_cells(world.size)
        cell_returns = sample_returns(phi, samples)
        best = ld.future_returns(cell_returns, moves, world.horizon)
        baselines = best[-1][:, start]
        for objective in objectives:
            values = []
            for bound in (True, False):
                actions, _ = ld.search_trajectory_wise(
                    objective, samples, baselines, phi, cell_returns, best, moves, start, bound=bound
                )
                sums = phi[ld.walk_cells(moves, start, actions)].sum(axis=0)
                values.append(deploy.trajectory_values(objective, sample_returns(sums[None], samples), baselines)[0])
            assert values[0] == values[1]


class LavalandWithoutObjectives(LavalandWorld):
    """Lavaland without the optional part, as a world that can only plan linear rewards."""

    plan_objective = None  # type: ignore[assignment]


def test_a_world_without_plan_objective_gets_the_fallback(cases):
    task, samples, _ = cases[0]
    world = LavalandWithoutObjectives(features=lv.ALL_FEATURES, size=4, horizon=6)
    assert not plans_objectives(world)
    plan = plan_deployment(world, DeployObjective("worst_case"), samples, task)
    assert plan.solver == "best_of_samples"
    assert plan.value == best_of_samples(SMALL, DeployObjective("worst_case"), samples, task).value
    with pytest.raises(InvalidInputError) as error:
        plan_deployment(world, DeployObjective("worst_case_stepwise"), samples, task)
    assert error.value.field == "kind"


def test_exactness_condition_on_the_weights_spread():
    assert deploy.returns_are_exact(np.exp(np.linspace(-3, 3, 10)).reshape(2, 5), horizon=20)
    assert not deploy.returns_are_exact(np.array([[2.0**-20, 2.0**20, 1.0, 1.0, 1.0]]), horizon=20)


def test_jax_objectives_match_the_numpy_definitions():
    import jax.numpy as jnp

    from ard_pp.deploy_mpc import objective_value

    rng = np.random.default_rng(11)
    returns, baselines = rng.normal(size=(6, 7)), rng.normal(size=7)
    objectives = TRAJECTORY_OBJECTIVES + SOFT_OBJECTIVES + [DeployObjective("broil", cvar_alpha=0.5)]
    for objective in objectives:
        expected = deploy.trajectory_values(objective, returns, baselines)
        for row, value in zip(returns, expected):
            got = float(objective_value(objective, jnp.asarray(row - baselines, jnp.float32)))
            assert got == pytest.approx(value, rel=1e-5, abs=1e-5)


def test_highway_gradient_ascent_improves_on_the_best_of_samples():
    from ard_pp.deploy_mpc import plan_objective_by_gradient
    from ard_pp.env import make_world
    from ard_pp.env.base import batched_feature_sums

    world = make_world("highway")
    planner = world.planner_presets["quick"]
    samples = np.exp(np.random.default_rng(0).normal(size=(3, len(world.features)))).astype(np.float32)
    tasks = world.deploy_tasks()[:2]
    improved = 0
    for objective in (DeployObjective("worst_case"), DeployObjective("broil", broil_lambda=0.5, cvar_alpha=0.4)):
        for task in tasks:
            start = best_of_samples(world, objective, samples, task, planner)
            plan = plan_objective_by_gradient(world, planner, objective, samples, task)
            assert plan.value >= start.value
            np.testing.assert_array_equal(plan.baselines, start.baselines)
            # The value is that of the returned controls, rescored through the world contract.
            features = batched_feature_sums(world, task[None], plan.controls[None])
            rescored = deploy.trajectory_values(objective, sample_returns(features, samples), plan.baselines)[0]
            assert rescored == pytest.approx(plan.value, rel=1e-5, abs=1e-5)
            improved += plan.solver == "gradient"
    assert improved >= 3
    with pytest.raises(InvalidInputError) as error:  # plan_deployment resolves map to a one-sample mean
        plan_objective_by_gradient(world, planner, DeployObjective("map"), samples, tasks[0])
    assert error.value.field == "kind"


def test_highway_plan_deployment_ascends_trajectory_and_stepwise_objectives():
    """plan_deployment on the highway runs its gradient solver (with the planner passed), never below
    the best of the sample-optimal plans, and step-wise objectives are ascended step by step."""
    import jax
    import jax.numpy as jnp

    from ard_pp.deploy_mpc import start_plan
    from ard_pp.env import make_world
    from ard_pp.env.base import rollout

    world = make_world("highway")
    planner = world.planner_presets["quick"]
    # Three samples, as above: the same shapes share the compiled ascent.
    samples = np.exp(np.random.default_rng(1).normal(size=(3, len(world.features)))).astype(np.float32)
    task = world.deploy_tasks()[7]
    assert plans_objectives(world)
    for objective in (DeployObjective("worst_case"), DeployObjective("worst_case_stepwise"),
                      DeployObjective("soft_worst_case_stepwise", temperature=2.0)):  # fmt: skip
        start = start_plan(world, planner, objective, samples, task)
        plan = plan_deployment(world, objective, samples, task, planner)
        assert plan.solver == "gradient"
        assert plan.value > start.value
        np.testing.assert_array_equal(plan.baselines, start.baselines)
        # The value is that of the returned controls, rolled out and scored step by step here.
        states = rollout(world, world.initial_state(jnp.asarray(task)), jnp.asarray(plan.controls))
        per_step = jax.vmap(world.step_features, in_axes=(0, 0, None, 0))(
            states[:-1], jnp.asarray(plan.controls), jnp.asarray(task), jnp.arange(world.horizon, dtype=jnp.float32)
        )
        per_step = np.asarray(per_step)
        np.testing.assert_allclose(plan.features, per_step.sum(axis=0), rtol=1e-5, atol=1e-5)
        if objective.stepwise:
            step_returns = sample_returns(per_step, samples)[None]  # (1, H, S)
            rescored = deploy.stepwise_values(objective, step_returns, plan.baselines)[0]
        else:
            returns = sample_returns(per_step.sum(axis=0)[None], samples)
            rescored = deploy.trajectory_values(objective, returns, plan.baselines)[0]
        assert rescored == pytest.approx(plan.value, rel=1e-5, abs=1e-5)
        if objective.kind == "worst_case_stepwise":  # a sum of per-step minima is at most the minimum of the sums
            assert plan.value <= float(np.min(plan.returns - plan.baselines)) + 1e-6


def test_highway_gradient_solver_takes_the_designer_baseline():
    """The highway's ascent with b = W·φ̄₀: the baselines are the designer's, the value is never below
    its best-of-samples start, and the mean's plan does not depend on the baseline."""
    from ard_pp.deploy_mpc import start_plan
    from ard_pp.env import make_world

    world = make_world("highway")
    planner = world.planner_presets["quick"]
    samples = np.exp(np.random.default_rng(1).normal(size=(3, len(world.features)))).astype(np.float32)
    task = world.deploy_tasks()[7]
    approved = start_plan(world, planner, DeployObjective("mean"), samples, task).features.astype(np.float64)
    objective = DeployObjective("worst_case", baseline="designer", baseline_features=tuple(approved.tolist()))
    start = start_plan(world, planner, objective, samples, task)
    np.testing.assert_array_equal(start.baselines, sample_returns(approved[None], samples)[0])
    plan = plan_deployment(world, objective, samples, task, planner)
    np.testing.assert_array_equal(plan.baselines, start.baselines)
    assert plan.value >= start.value
    rescored = deploy.trajectory_values(objective, sample_returns(plan.features[None], samples), plan.baselines)[0]
    assert rescored == pytest.approx(plan.value, rel=1e-9, abs=1e-9)
