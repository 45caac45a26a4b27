"""Deployment objectives: from S posterior samples of the reward weights to one executed plan.

Reference: docs/deploy.md. A posterior is S equal-weight samples W (S, F) of the linear weights
w = exp(θ). A trajectory ξ with feature sums Φ(ξ) (F,) has a return R_s(ξ) = W_s·Φ(ξ) under each
sample and, relative to a baseline b (S,), r_s(ξ) = R_s(ξ) − b_s. The objectives (`KINDS`):

| kind | value of ξ |
|---|---|
| `mean` | E_s[r_s(ξ)] = w̄·Φ(ξ) − E_s[b_s], w̄ the samples' arithmetic mean (plan with w̄) |
| `map` | r_ŝ(ξ), ŝ the sample with the largest unnormalised log posterior (`log_posterior=`) |
| `worst_case` | min_s r_s(ξ) (IRD's risk-averse planner, trajectory-wise) |
| `soft_worst_case` | −τ log Σ_s exp(−r_s(ξ)/τ), temperature τ > 0 |
| `broil` | λ E_s[r_s(ξ)] + (1 − λ) CVaR_α(r(ξ)), the lower α tail, equal sample weights |
| `worst_case_stepwise` | Σ_t min_s [r_s(x_t) − b_s/H] (one step's reward, the baseline's per-step share) |
| `soft_worst_case_stepwise` | Σ_t −τ log Σ_s exp(−[r_s(x_t) − b_s/H]/τ) |

The baseline (`BASELINES`): `optimum` (default) b_s = max_ξ R_s(ξ), each sample's own optimum on
the environment, so r_s is minus the sample's regret, as IRD does: samples of very different scale
(a posterior over exp(θ) spans orders of magnitude) become comparable, and what no trajectory can
change (how good the environment is under sample s) is subtracted before samples are compared;
without it the worst case is decided by the sample with the largest weights. `none`: b_s = 0.
`designer`: b_s = W_s·φ̄₀, the return under sample s of reference feature sums φ̄₀ (F,) the caller
supplies (`baseline_features`); in the design loop the mean, over the designer's environments, of
the feature sums of the proxies' plans there (`designer_features`: the behaviour the designer
watched and approved). Then r_s(ξ) = W_s·(Φ(ξ) − φ̄₀) is how much better or worse than the approved
behaviour ξ is under sample s, as IRD's risk-averse planner compares samples: a feature the designer
never saw (φ̄₀ = 0 there) counts purely as a departure from the evidence, and no sample calls a
detour around it a regret merely because it rates the feature cheaply on this environment (what the
`optimum` baseline does). The baseline does not depend on ξ, so it changes only how the samples are
compared (the worst case, CVaR), never the mean's plan.

The scale (`SCALES`): `none` (default) leaves the samples as they are; `designer` divides each by
the size of its return of the approved behaviour, W_s / (|W_s|·|φ̄₀|) (needs `baseline_features`,
as the designer baseline does), before anything else. A proxy barely pins down the posterior's
overall scale (under a log-uniform prior the samples' weights span e^±15), so without it whichever
sample has the largest weights decides a worst case or a CVaR; with it every sample speaks in units
of what the designer approved, and a feature the designer never exercised (φ̄₀ = 0: lava on
lava-free maps) does not enter the unit, so a sample that fears it keeps its full say. On
Lavaland's deploy experiment the step-wise worst case over designer-scaled samples against the
designer baseline enters lava 9-30x less often than the posterior mean (docs/deploy.md). Values,
returns and baselines are then in the scaled units; `map` picks its sample before scaling.

Solvers, through the world contract (`ard_pp.env.base.plans_objectives`): a world with
`plan_objective` solves the objective itself (Lavaland exactly: `ard_pp.env.lavaland_deploy`;
the highway by gradient ascent from the best sample-optimal plan: `ard_pp.deploy_mpc`);
any other world gets `best_of_samples`: the best, under the objective, of the S sample-optimal
plans and the plan of w̄ (step-wise objectives are refused there: they need per-step rewards).
Returns and values are float64 (weights are float32 on the wire; see `sample_returns`).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, NamedTuple, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ard_pp.env.base import World, plans_objectives
from ard_pp.errors import InvalidInputError

if TYPE_CHECKING:
    from ard_pp.executors import Executor
    from ard_pp.model import ModelConfig, ObservationData

log = logging.getLogger(__name__)

Kind = Literal[
    "mean", "map", "worst_case", "soft_worst_case", "broil", "worst_case_stepwise", "soft_worst_case_stepwise"
]
Baseline = Literal["optimum", "none", "designer"]
Scale = Literal["none", "designer"]
KINDS: tuple[str, ...] = get_args(Kind)
BASELINES: tuple[str, ...] = get_args(Baseline)
SCALES: tuple[str, ...] = get_args(Scale)
STEPWISE_KINDS = ("worst_case_stepwise", "soft_worst_case_stepwise")
MAX_SAMPLES = 256  # S cap: the exact search compares (S,) return vectors pairwise per cell and step


@dataclass(frozen=True)
class DeployObjective:
    """A deployment objective (see the module's table); validated on construction.

    Attributes:
      kind: one of `KINDS`.
      baseline: one of `BASELINES` (default `optimum`: each sample's own optimum).
      temperature: τ > 0 of the soft worst cases (ignored by the others).
      broil_lambda: λ in [0, 1] of `broil` (1: the mean, 0: CVaR alone).
      cvar_alpha: α in (0, 1) of `broil`: the lower tail's share of the samples.
      baseline_features: φ̄₀ (F,) of the `designer` baseline and scale (refused without either). It
        may be left None here and given to `plan_deployment` (`baseline_features=`, which checks its
        shape against the world's features); planning either without it is refused.
      scale: one of `SCALES` (default `none`; `designer`: each sample divided by |W_s|·|φ̄₀|).

    Raises:
      InvalidInputError: naming the field (`kind`, `baseline`, `temperature`, `broil_lambda`,
        `cvar_alpha`, `baseline_features`, `scale`).
    """

    kind: Kind = "mean"
    baseline: Baseline = "optimum"
    temperature: float = 1.0
    broil_lambda: float = 0.5
    cvar_alpha: float = 0.1
    baseline_features: tuple[float, ...] | None = None
    scale: Scale = "none"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InvalidInputError(
                f"unknown deployment objective {str(self.kind)[:64]!r}; known: {list(KINDS)}", "kind"
            )
        if self.baseline not in BASELINES:
            raise InvalidInputError(
                f"unknown baseline {str(self.baseline)[:64]!r}; known: {list(BASELINES)}", "baseline"
            )
        if not (math.isfinite(self.temperature) and self.temperature > 0):
            raise InvalidInputError(
                f"temperature must be a positive finite number, got {self.temperature}", "temperature"
            )
        if not (0.0 <= self.broil_lambda <= 1.0):  # NaN fails too
            raise InvalidInputError(f"broil_lambda must be in [0, 1], got {self.broil_lambda}", "broil_lambda")
        if not (0.0 < self.cvar_alpha < 1.0):
            raise InvalidInputError(f"cvar_alpha must be in (0, 1), got {self.cvar_alpha}", "cvar_alpha")
        if self.scale not in SCALES:
            raise InvalidInputError(f"unknown scale {str(self.scale)[:64]!r}; known: {list(SCALES)}", "scale")
        if self.uses_designer_features:
            if self.baseline_features is not None and not all(math.isfinite(v) for v in self.baseline_features):
                raise InvalidInputError("baseline_features has non-finite values", "baseline_features")
        elif self.baseline_features is not None:
            raise InvalidInputError(
                f"baseline_features is only used by the designer baseline or scale, not baseline {self.baseline!r} "
                f"with scale {self.scale!r}",
                "baseline_features",
            )

    @property
    def uses_designer_features(self) -> bool:
        """Whether the objective needs the reference feature sums φ̄₀ (the designer baseline or scale)."""
        return self.baseline == "designer" or self.scale == "designer"

    @property
    def stepwise(self) -> bool:
        """Whether the objective sums per-step minima (needs per-step rewards) rather than scoring R(ξ)."""
        return self.kind in STEPWISE_KINDS


class DeployPlan(NamedTuple):
    """One environment's deployment plan under an objective.

    Attributes:
      controls: executed controls (H, control_dim).
      states: visited states (H + 1, state_dim), start first.
      features: feature sums Φ (F,).
      violations: violation name -> step count.
      value: the objective's value of the plan (float64).
      returns: R_s of the plan under each sample (S,) float64.
      baselines: b_s (S,) float64 (zeros for `none`, W·φ̄₀ for `designer`).
      solver: "exact" (Lavaland solved it), "gradient" (the MPC's ascent improved on the start) or
        "best_of_samples" (the generic fallback, or an MPC start the ascent did not improve).
    """

    controls: NDArray[Any]
    states: NDArray[Any]
    features: NDArray[Any]
    violations: dict[str, int]
    value: float
    returns: NDArray[np.float64]
    baselines: NDArray[np.float64]
    solver: str


def check_samples(world: World, weights_samples: ArrayLike) -> NDArray[np.float32]:
    """Posterior samples of the linear weights as float32 (S, F), 1 <= S <= `MAX_SAMPLES`, finite.

    Raises:
      InvalidInputError: field `weights_samples`.
    """
    array = np.asarray(weights_samples, dtype=np.float32)
    num_features = len(world.features)
    if array.ndim != 2 or array.shape[1] != num_features:
        raise InvalidInputError(
            f"weights_samples must have shape (S, {num_features}), got {np.shape(weights_samples)}", "weights_samples"
        )
    if not 1 <= array.shape[0] <= MAX_SAMPLES:
        raise InvalidInputError(
            f"weights_samples must hold 1 to {MAX_SAMPLES} samples, got {array.shape[0]}", "weights_samples"
        )
    if not np.isfinite(array).all():
        raise InvalidInputError("weights_samples has non-finite values", "weights_samples")
    return array


def check_baseline_features(world: World, baseline_features: ArrayLike) -> tuple[float, ...]:
    """Reference feature sums φ̄₀ as a tuple of F finite floats (what `DeployObjective` holds).

    Raises:
      InvalidInputError: field `baseline_features`.
    """
    array = np.asarray(baseline_features, dtype=np.float64)
    num_features = len(world.features)
    if array.shape != (num_features,):
        raise InvalidInputError(
            f"baseline_features must have shape ({num_features},), got {np.shape(baseline_features)}",
            "baseline_features",
        )
    if not np.isfinite(array).all():
        raise InvalidInputError("baseline_features has non-finite values", "baseline_features")
    return tuple(float(value) for value in array)


def fixed_baselines(objective: DeployObjective, weights_samples: ArrayLike) -> NDArray[np.float64] | None:
    """b (S,) float64 where it does not depend on the environment: zeros for `none`, W·φ̄₀ for
    `designer` (summed as `sample_returns` does); None for `optimum` (each solver computes it).

    Raises:
      InvalidInputError: field `baseline_features`, for the designer baseline without it or with a
        length other than the samples' F.
    """
    samples = np.asarray(weights_samples)
    if objective.baseline == "none":
        return np.zeros(samples.shape[0])
    if objective.baseline == "designer":
        if objective.baseline_features is None:
            raise InvalidInputError(
                "the designer baseline needs baseline_features (the reference feature sums φ̄₀)", "baseline_features"
            )
        reference = np.asarray(objective.baseline_features, dtype=np.float64)
        if reference.shape != (samples.shape[1],):
            raise InvalidInputError(
                f"baseline_features must have shape ({samples.shape[1]},), got {reference.shape}", "baseline_features"
            )
        designer: NDArray[np.float64] = sample_returns(reference[None], samples)[0]
        return designer
    return None


def designer_scaled(weights_samples: ArrayLike, baseline_features: ArrayLike) -> NDArray[np.float32]:
    """W_s / (|W_s|·|φ̄₀|) (S, F) float32: each sample in units of the size of its return of the
    approved behaviour (|W_s|·|φ̄₀| bounds |W_s·φ̄₀| and equals it where each feature keeps one sign).

    Raises:
      InvalidInputError: field `baseline_features`, where a sample's unit is not positive and finite
        (φ̄₀ zero on every feature the sample weighs).
    """
    samples = np.asarray(weights_samples, dtype=np.float64)
    units = np.abs(samples) @ np.abs(np.asarray(baseline_features, dtype=np.float64))
    if not (np.isfinite(units).all() and (units > 0).all()):
        raise InvalidInputError(
            "the designer scale needs baseline_features that every sample gives a nonzero return", "baseline_features"
        )
    with np.errstate(over="ignore"):  # an overflow is refused just below, with the field named
        scaled: NDArray[np.float32] = (samples / units[:, None]).astype(np.float32)
    if not np.isfinite(scaled).all():  # float32 overflow: units far below the weights' size
        raise InvalidInputError("the designer-scaled samples overflow float32", "baseline_features")
    return scaled


def designer_features(observations: Any) -> NDArray[np.float64]:
    """φ̄₀ (F,) of the `designer` baseline from a session's observations (`Evidence.observations`):
    the mean over every (observation, environment) pair of the feature sums of the proxy's plan there,
    the trajectories the designer watched and approved (planned with the world's planner).

    Raises:
      InvalidInputError: field `baseline_features`, without observations.
    """
    rows = [np.asarray(observation.proxy_features, dtype=np.float64) for observation in observations]
    if not rows:
        raise InvalidInputError("the designer baseline needs at least one observation", "baseline_features")
    result: NDArray[np.float64] = np.concatenate(rows).mean(axis=0)
    return result


def sample_returns(features: ArrayLike, weights_samples: ArrayLike) -> NDArray[np.float64]:
    """R[n, s] = W_s·Φ_n in float64, summed feature by feature in order.

    The fixed order makes the value of a trajectory the same bits whatever batch it is scored in.
    Float32 weights times the integer-valued feature sums of Lavaland are exact in float64 as long
    as the weights' binary exponents span fewer than about 53 − 24 − log2(H·F) bits (see
    `returns_are_exact`); then every comparison of returns is exact.

    Args:
      features: Φ (N, F).
      weights_samples: W (S, F).

    Returns:
      (N, S) float64.
    """
    phi = np.asarray(features, dtype=np.float64)
    weights = np.asarray(weights_samples, dtype=np.float64)
    total = np.zeros((phi.shape[0], weights.shape[0]))
    for f in range(weights.shape[1]):
        total += phi[:, f, None] * weights[None, :, f]
    return total


def returns_are_exact(weights_samples: ArrayLike, horizon: int) -> bool:
    """Whether every sum Σ_f k_f·W_sf with integers |k_f| <= 2·horizon² (returns, baselines, the
    step-wise scaling by H) is exact in float64 for these float32 weights."""
    weights = np.abs(np.asarray(weights_samples, dtype=np.float32).astype(np.float64))
    nonzero = weights[weights > 0]
    if nonzero.size == 0:
        return True
    lowest_bit = np.floor(np.log2(nonzero.min())) - 23  # float32: 24 significant bits
    bound = np.log2(nonzero.max() * 2 * horizon**2 * weights.shape[-1] * 2 + 1)
    return bool(bound - lowest_bit <= 53)


def cvar(values: ArrayLike, alpha: float) -> NDArray[np.float64]:
    """CVaR_α of the lower tail of S equally weighted values, per row: the mean of the lowest α·S
    values, the boundary value counted with its fractional share.

    CVaR_α = (Σ_{i<k} v_(i) + (αS − k) v_(k)) / (αS), k = floor(αS), v_(i) ascending.

    Args:
      values: (N, S).

    Returns:
      (N,) float64.
    """
    ordered = np.sort(np.asarray(values, dtype=np.float64), axis=-1)
    num = ordered.shape[-1]
    mass = alpha * num
    whole = min(int(math.floor(mass)), num)
    tail = np.sum(ordered[..., :whole], axis=-1)
    if whole < num and mass > whole:
        tail = tail + (mass - whole) * ordered[..., whole]
    result: NDArray[np.float64] = tail / mass
    return result


def soft_minimum(values: ArrayLike, temperature: float) -> NDArray[np.float64]:
    """−τ log Σ_s exp(−v_s/τ) per row of (N, S) values, computed stably (shifted by the row's min).

    Note: this is min_s v_s minus up to τ log S (the sum, not the mean, as the objective is defined).
    """
    array = np.asarray(values, dtype=np.float64)
    low = np.min(array, axis=-1, keepdims=True)
    result: NDArray[np.float64] = low[..., 0] - temperature * np.log(
        np.sum(np.exp(-(array - low) / temperature), axis=-1)
    )
    return result


def trajectory_values(
    objective: DeployObjective, returns: ArrayLike, baselines: ArrayLike, map_index: int | None = None
) -> NDArray[np.float64]:
    """The value of trajectory-wise objectives from returns R (N, S) and baselines b (S,) -> (N,).

    Every trajectory-wise objective is a non-decreasing function of r = R − b (the exact Lavaland
    search relies on it). `map` needs `map_index` (the MAP sample's row in W).
    """
    regret_relative = np.asarray(returns, dtype=np.float64) - np.asarray(baselines, dtype=np.float64)[None, :]
    kind = objective.kind
    if kind == "mean":
        result: NDArray[np.float64] = np.mean(regret_relative, axis=-1)
    elif kind == "map":
        if map_index is None:
            raise InvalidInputError("the map objective needs the MAP sample (log_posterior)", "log_posterior")
        result = regret_relative[:, map_index]
    elif kind == "worst_case":
        result = np.min(regret_relative, axis=-1)
    elif kind == "soft_worst_case":
        result = soft_minimum(regret_relative, objective.temperature)
    elif kind == "broil":
        mean = np.mean(regret_relative, axis=-1)
        result = objective.broil_lambda * mean + (1.0 - objective.broil_lambda) * cvar(
            regret_relative, objective.cvar_alpha
        )
    else:
        raise InvalidInputError(f"{kind!r} is step-wise: use stepwise_values", "kind")
    return result


def stepwise_cell_values(
    objective: DeployObjective, step_returns: ArrayLike, baselines: ArrayLike, horizon: int
) -> NDArray[np.float64]:
    """One step's contribution, scaled as summed by `stepwise_values`, per row of step returns (..., S).

    `worst_case_stepwise`: min_s (H·W_s·φ − b_s), exact in float64 (divided by H once, after
    summing); `soft_worst_case_stepwise`: −τ log Σ_s exp(−(W_s·φ − b_s/H)/τ) (no scaling).
    """
    rewards = np.asarray(step_returns, dtype=np.float64)
    shares = np.asarray(baselines, dtype=np.float64)
    if objective.kind == "worst_case_stepwise":
        result: NDArray[np.float64] = np.min(horizon * rewards - shares, axis=-1)
        return result
    if objective.kind == "soft_worst_case_stepwise":
        return soft_minimum(rewards - shares / horizon, objective.temperature)
    raise InvalidInputError(f"{objective.kind!r} is not step-wise", "kind")


def stepwise_divisor(objective: DeployObjective, horizon: int) -> int:
    """What the sum of `stepwise_cell_values` over the steps is divided by (H for the hard form)."""
    return horizon if objective.kind == "worst_case_stepwise" else 1


def stepwise_values(objective: DeployObjective, step_returns: ArrayLike, baselines: ArrayLike) -> NDArray[np.float64]:
    """Step-wise objectives from per-step returns W_s·φ(x_t) (N, H, S) and baselines b (S,) -> (N,).

    worst_case_stepwise = Σ_t min_s [W_s·φ(x_t) − b_s/H], computed as (Σ_t min_s [H·W_s·φ(x_t) − b_s]) / H
    (the same number, exact before the one division); the soft form replaces min by the soft minimum.
    """
    rewards = np.asarray(step_returns, dtype=np.float64)
    horizon = rewards.shape[1]
    per_step = stepwise_cell_values(objective, rewards, baselines, horizon)  # (N, H)
    total = np.zeros(rewards.shape[0])
    for t in range(horizon):  # in time order: the same bits as the solvers' forward sums
        total += per_step[:, t]
    result: NDArray[np.float64] = total / stepwise_divisor(objective, horizon)
    return result


def map_index(log_posterior: ArrayLike, num_samples: int) -> int:
    """The row of the sample with the largest unnormalised log posterior (the first if tied).

    Raises:
      InvalidInputError: field `log_posterior` (wrong length or no finite value).
    """
    values = np.asarray(log_posterior, dtype=np.float64).reshape(-1)
    if values.shape[0] != num_samples:
        raise InvalidInputError(f"log_posterior must hold {num_samples} values, got {values.shape[0]}", "log_posterior")
    if not np.isfinite(values).any() or np.isnan(values).any():
        raise InvalidInputError("log_posterior needs finite values (NaN refused)", "log_posterior")
    return int(np.argmax(values))


def log_posterior_of(weights_samples: ArrayLike, data: ObservationData, config: ModelConfig) -> NDArray[np.float64]:
    """The unnormalised log posterior (S,) of samples of the linear weights (S, F), at θ = log w.

    `Posterior` carries no per-draw density, so the MAP sample is found by evaluating the model
    (`ard_pp.model.log_posterior`) on the session's observations (`Evidence.data()`).
    """
    log_weights = np.log(np.asarray(weights_samples, dtype=np.float32))
    return np.asarray(_batched_log_posterior()(log_weights, data, config), dtype=np.float64)


@functools.cache
def _batched_log_posterior() -> Any:
    """`ard_pp.model.log_posterior` over a batch of θ (S, F), compiled once per shape and model
    config (JAX is imported on first use: the service's schemas import this module)."""
    import jax

    from ard_pp.model import log_posterior

    return jax.jit(jax.vmap(log_posterior, in_axes=(0, None, None)), static_argnums=2)


def plan_deployment(
    world: World,
    objective: DeployObjective,
    weights_samples: ArrayLike,
    task: ArrayLike,
    planner: Any = None,
    log_posterior: ArrayLike | None = None,
    executor: Executor | None = None,
    baseline_features: ArrayLike | None = None,
) -> DeployPlan:
    """The deployment plan of one environment `task` (D,) under `objective` over samples (S, F).

    `baseline_features` (F,): φ̄₀ of the `designer` baseline or scale (e.g. `designer_features` of
    the session's observations); it replaces the objective's own, and needs one of them.

    `map` is reduced to the mean objective over the MAP sample alone (maximising r_ŝ), so worlds
    never see it. A world with `plan_objective` solves the objective itself (with `planner`, where
    it plans with one: the highway's MPC); any other gets `best_of_samples` (planned with `planner`,
    the world's default when None).

    Raises:
      InvalidInputError: bad samples, task, `log_posterior`, `baseline_features` (missing for the
        designer baseline or scale, given without either, wrong shape, non-finite, or a sample's
        designer unit zero), or a step-wise objective on a world without `plan_objective` (field `kind`).
    """
    from ard_pp.validation import check_tasks

    samples = check_samples(world, weights_samples)
    if baseline_features is not None:  # DeployObjective refuses it where neither designer option needs it
        objective = dataclasses.replace(objective, baseline_features=check_baseline_features(world, baseline_features))
    elif objective.baseline_features is not None:
        check_baseline_features(world, objective.baseline_features)
    if objective.scale == "designer" and objective.baseline_features is None:
        raise InvalidInputError(
            "the designer scale needs baseline_features (the reference feature sums φ̄₀)", "baseline_features"
        )
    fixed_baselines(objective, samples)  # the designer baseline without φ̄₀ is refused before any planning
    tasks = check_tasks(world, np.asarray(task, dtype=np.float32).reshape(1, -1), name="task")
    if objective.kind == "map":
        if log_posterior is None:
            raise InvalidInputError("the map objective needs each sample's log posterior", "log_posterior")
        best = map_index(log_posterior, samples.shape[0])
        samples = samples[best : best + 1]
        objective = dataclasses.replace(objective, kind="mean")
    if objective.scale == "designer":
        assert objective.baseline_features is not None  # checked above
        samples = designer_scaled(samples, objective.baseline_features)
        # Solvers see the scaled samples and an unscaled objective (φ̄₀ kept for the designer baseline).
        kept = objective.baseline_features if objective.baseline == "designer" else None
        objective = dataclasses.replace(objective, scale="none", baseline_features=kept)
    if plans_objectives(world):
        return world.plan_objective(objective, samples, tasks[0], planner)
    return best_of_samples(world, objective, samples, tasks[0], planner, executor)


def best_of_samples(
    world: World,
    objective: DeployObjective,
    weights_samples: ArrayLike,
    task: ArrayLike,
    planner: Any = None,
    executor: Executor | None = None,
) -> DeployPlan:
    """The generic solver: the best under `objective` of the S sample-optimal plans and w̄'s plan.

    Each sample's optimum is planned with the world's own planner (`plan_trajectories`), so on any
    world (a remote one included) this is the trivial robust baseline. With the `optimum` baseline,
    b_s is the best return under sample s among these S + 1 candidates (its own plan, for an exact
    planner; never worse than it for an approximate one); the others' b is `fixed_baselines`. Ties
    go to the first candidate: the samples in order, then w̄.

    Raises:
      InvalidInputError: a step-wise objective (field `kind`) or `map` (use `plan_deployment`).
    """
    from ard_pp.plan import plan_trajectories

    if objective.stepwise:
        raise InvalidInputError(
            f"{objective.kind!r} needs per-step rewards; world {world.name!r} has no plan_objective, so only "
            "trajectory-wise objectives are available on it",
            "kind",
        )
    if objective.kind == "map":
        raise InvalidInputError("best_of_samples takes the MAP sample as a one-sample mean (plan_deployment)", "kind")
    samples = check_samples(world, weights_samples)
    fixed = fixed_baselines(objective, samples)  # refused before planning where φ̄₀ is missing
    candidates = np.concatenate([samples, samples.mean(axis=0, keepdims=True)])
    task_row = np.asarray(task, dtype=np.float32).reshape(1, -1)
    plans = plan_trajectories(
        candidates, np.repeat(task_row, len(candidates), axis=0), planner, world, executor=executor
    )
    returns = sample_returns(plans.features, samples)  # (S + 1, S)
    baselines = np.max(returns, axis=0) if fixed is None else fixed
    values = trajectory_values(objective, returns, baselines)
    return best_candidate(plans, values, returns, baselines)


def best_candidate(
    plans: Any, values: NDArray[np.float64], returns: NDArray[np.float64], baselines: NDArray[np.float64]
) -> DeployPlan:
    """The `best_of_samples` plan: candidate argmax(values) (the first among equals) of planned
    candidates `plans` (a `plan_trajectories` result of C rows), values (C,), returns (C, S)."""
    best = int(np.argmax(values))
    return DeployPlan(
        controls=plans.controls[best],
        states=plans.states[best],
        features=plans.features[best],
        violations={name: int(counts[best]) for name, counts in plans.violations.items()},
        value=float(values[best]),
        returns=returns[best],
        baselines=baselines,
        solver="best_of_samples",
    )
