"""The assisted design loop: one immutable session value and pure steps on it.

    session = start_session(DesignConfig(...), seed=0)
    session = update(session, proxy, [task])          # a proxy from the designer (or simulated_update)
    proposal = propose(session, "max_info", top_k=1)  # the next environment to look at
    report = evaluate(session, reference)             # regret on held-out environments

Every random draw comes from `jax.random.fold_in(key(seed), step)`, so a session rebuilt from its
observations proposes exactly what the original would have. A step that fails raises and leaves
the session it was given untouched. Every step that plans takes `executor=` (where the planning
chunks run, `ard_pp.executors`; a fresh `LocalExecutor()` when omitted): an executor is a runtime
resource, not part of the session, so it is neither stored nor compared.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import jax
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ard_pp import acquire, evidence
from ard_pp.deprecation import renamed_keywords
from ard_pp.env import default_world
from ard_pp.env.base import World
from ard_pp.errors import InvalidInputError
from ard_pp.evaluate import DeployReference, Evaluation, evaluate_weights, true_weights_for
from ard_pp.executors import Executor
from ard_pp.infer import InferenceConfig, Posterior, SIRConfig, backend_of, default_config, infer
from ard_pp.model import ModelConfig

# Stream identifiers for fold_in: each kind of draw has its own key stream.
_NORMALISERS, _INFERENCE, _PROPOSAL, _DESIGNER, _EVALUATION = range(5)
MAX_SEED = 2**64 - 1


def seed_key(seed: int) -> jax.Array:
    """The PRNG key of a 64-bit seed: distinct keys for every seed in [0, 2^64).

    Seeds below 2^32 give `jax.random.key(seed)` itself (the keys of earlier releases); larger ones
    fold their upper 32 bits into the key of the lower 32.

    Raises:
      ValueError: a seed outside [0, 2^64).
    """
    seed = int(seed)
    if not 0 <= seed <= MAX_SEED:
        raise ValueError(f"seeds are integers in [0, 2^64), got {seed}")
    key = jax.random.key(seed & 0xFFFFFFFF)
    return key if seed >> 32 == 0 else jax.random.fold_in(key, seed >> 32)


@dataclass(frozen=True, init=False)
class DesignConfig:
    """Static settings of a design session.

    Attributes:
      world: the world (active features included); the default world when omitted.
      model: the observation model (β, prior box, K normalisers, mode).
      planner: the world's planner settings for every trajectory (None: `world.default_planner`).
      inference: the inference backend's config, whose type picks the backend: `SIRConfig()`
        (the default), `SMCConfig()`, `NUTSConfig()` or `RWMConfig()` (`ard_pp.infer`).
      acquisition: the acquisition's sizes and estimator.

    `DesignConfig(backend="smc", backend_settings=SMCConfig(...))` (ard-pp <= 0.1) still works,
    as do reading `config.backend` / `config.backend_settings`, with a DeprecationWarning; the
    backend's name is `ard_pp.infer.backend_of(config.inference)`.
    """

    world: World
    model: ModelConfig
    planner: Any
    inference: InferenceConfig
    acquisition: acquire.AcquisitionConfig

    def __init__(
        self,
        world: World | None = None,
        model: ModelConfig | None = None,
        planner: Any = None,
        inference: InferenceConfig | None = None,
        acquisition: acquire.AcquisitionConfig | None = None,
        *,
        backend: str | None = None,
        backend_settings: InferenceConfig | None = None,
    ) -> None:
        if backend is not None or backend_settings is not None:
            warnings.warn(
                "DesignConfig(backend=..., backend_settings=...) is deprecated; pass inference=SIRConfig(...) "
                "(or SMCConfig, NUTSConfig, RWMConfig): the config's type picks the backend",
                DeprecationWarning,
                stacklevel=2,
            )
            inference = _deprecated_inference(inference, backend, backend_settings)
        inference = SIRConfig() if inference is None else inference
        backend_of(inference)  # a clear error for anything but a backend's settings
        world = default_world() if world is None else world
        for name, value in (
            ("world", world),
            ("model", ModelConfig() if model is None else model),
            ("planner", world.default_planner if planner is None else planner),
            ("inference", inference),
            ("acquisition", acquire.AcquisitionConfig() if acquisition is None else acquisition),
        ):
            object.__setattr__(self, name, value)

    @property
    def backend(self) -> str:
        """Deprecated: the backend's name, `ard_pp.infer.backend_of(config.inference)`."""
        warnings.warn(
            "DesignConfig.backend is deprecated; use ard_pp.infer.backend_of(config.inference)",
            DeprecationWarning,
            stacklevel=2,
        )
        return backend_of(self.inference)

    @property
    def backend_settings(self) -> InferenceConfig:
        """Deprecated name of `inference`."""
        warnings.warn(
            "DesignConfig.backend_settings is deprecated; use DesignConfig.inference", DeprecationWarning, stacklevel=2
        )
        return self.inference

    def __setstate__(self, state: dict[str, object]) -> None:
        # A configuration pickled by ard-pp <= 0.1 (the service's snapshots) has backend and
        # backend_settings instead of inference.
        if "inference" not in state:
            state = dict(state)
            settings = state.pop("backend_settings", None)
            backend = str(state.pop("backend", "sir"))
            state["inference"] = default_config(backend) if settings is None else settings
        self.__dict__.update(state)


def _deprecated_inference(
    inference: InferenceConfig | None, backend: str | None, backend_settings: InferenceConfig | None
) -> InferenceConfig:
    """The inference settings the deprecated `backend=` / `backend_settings=` spelling means."""
    if inference is not None:
        raise InvalidInputError(
            "pass either inference= or the deprecated backend= / backend_settings=, not both", "inference"
        )
    if backend_settings is None:
        return default_config("sir" if backend is None else backend)
    if backend is not None and backend != backend_of(backend_settings):
        expected = type(default_config(backend)).__name__
        raise InvalidInputError(
            f"backend {backend!r} takes {expected}, got {type(backend_settings).__name__}", "backend_settings"
        )
    return backend_settings


class UpdateRecord(NamedTuple):
    """What one update did: the proxy, its environment set, and the belief afterwards."""

    proxy: NDArray[Any]
    tasks: NDArray[Any]
    posterior_mean: NDArray[Any]
    posterior_sd: NDArray[Any]
    log_evidence_increment: float


@dataclass(frozen=True)
class DesignSession:
    """A design session: configuration, seed, evidence, the current posterior and its history.

    The session's world is `config.world`, the very object its evidence plans on (`world`):
    `add_feature` replaces both at once, and a session whose two differ is refused.
    """

    config: DesignConfig
    seed: int
    evidence: evidence.Evidence
    posterior: Posterior | None = None
    history: tuple[UpdateRecord, ...] = ()

    def __post_init__(self) -> None:
        if self.evidence.world != self.config.world:
            raise ValueError(
                f"the session's config names world {self.config.world.name!r} with features "
                f"{list(self.config.world.features)}, its evidence {self.evidence.world.name!r} with "
                f"{list(self.evidence.world.features)}: one world per session"
            )

    @property
    def world(self) -> World:
        """The session's world (active features included): `config.world`."""
        return self.config.world

    @property
    def version(self) -> int:
        """The number of updates applied."""
        return len(self.history)

    def key(self, stream: int, *extra: int) -> jax.Array:
        """The key of draw `stream` at this version (and `extra` sub-indices)."""
        key = jax.random.fold_in(jax.random.fold_in(seed_key(self.seed), stream), self.version)
        for index in extra:
            key = jax.random.fold_in(key, index)
        return key


def start_session(config: DesignConfig, seed: int = 0) -> DesignSession:
    """A new session with its normalisers drawn and nothing observed."""
    key = jax.random.fold_in(seed_key(seed), _NORMALISERS)
    return DesignSession(config, seed, evidence.new_evidence(key, config.world, config.model, config.planner))


def _log_evidence_increment(posterior: Posterior, previous: Posterior | None) -> float:
    if "log_evidence_increment" in posterior.info:
        return float(posterior.info["log_evidence_increment"])
    if "log_evidence" in posterior.info:
        before = float(previous.info.get("log_evidence", 0.0)) if previous is not None else 0.0
        return float(posterior.info["log_evidence"]) - before
    return float("nan")


def update(
    session: DesignSession,
    proxy: ArrayLike,
    new_tasks: ArrayLike,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> DesignSession:
    """The session after the designer gave `proxy` (F,) tuned on `new_tasks` (M, task_dim).

    The environment set follows the mode (independent: `new_tasks`; joint: every environment so far
    plus `new_tasks`). `progress(done, total)` follows the normalisers' planning; `executor` runs it.
    """
    environments = evidence.environment_set(session.evidence, new_tasks)
    gathered = evidence.observe(session.evidence, proxy, environments, progress=progress, executor=executor)
    return _reinfer(session, gathered, proxy=np.asarray(proxy, np.float32), tasks=environments)


def _reinfer(
    session: DesignSession, gathered: evidence.Evidence, proxy: NDArray[Any], tasks: NDArray[Any]
) -> DesignSession:
    config = session.config
    previous = (
        session.posterior
        if session.posterior is not None and session.posterior.features == gathered.world.features
        else None
    )
    posterior = infer(
        backend_of(config.inference),
        session.key(_INFERENCE),
        gathered.data(),
        config.model,
        gathered.world.features,
        config.inference,
        previous=previous,
    )
    record = UpdateRecord(proxy, tasks, posterior.mean(), posterior.sd(), _log_evidence_increment(posterior, previous))
    return replace(session, evidence=gathered, posterior=posterior, history=session.history + (record,))


def add_feature(
    session: DesignSession,
    name: str,
    reinfer: bool = True,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> DesignSession:
    """Feature augmentation: the world gains `name`, old observations are re-scored, normalisers
    redrawn and re-planned. With `reinfer`, the posterior is inferred afresh over F + 1 features (a
    new version); without, it is dropped until the next `update` (which then infers over F + 1)."""
    if not session.evidence.observations:
        world = session.world.with_feature(name)
        fresh = start_session(replace(session.config, world=world), session.seed)
        return replace(fresh, history=session.history)
    gathered = evidence.add_feature(
        session.key(_NORMALISERS), session.evidence, name, progress=progress, executor=executor
    )
    # One source of truth: the config names the world the evidence now plans on (the same object).
    config = replace(session.config, world=gathered.world)
    augmented = replace(session, config=config, evidence=gathered, posterior=None)
    if not reinfer:
        return augmented
    last = session.history[-1]
    return _reinfer(augmented, gathered, proxy=np.append(last.proxy, 0.0), tasks=last.tasks)


def simulated_update(
    session: DesignSession,
    new_tasks: ArrayLike,
    true_weights: ArrayLike | None = None,
    beta: float = 0.1,
    executor: Executor | None = None,
) -> DesignSession:
    """An update with the simulated designer (docs/model.md, "The simulated designer") choosing the proxy."""
    true_weights = true_weights_for(session.world) if true_weights is None else true_weights
    environments = evidence.environment_set(session.evidence, new_tasks)
    planned = evidence.plan_normalisers(session.evidence, environments, executor=executor)
    proxy = evidence.simulated_proxy(session.key(_DESIGNER), planned, environments, true_weights, beta)
    return update(replace(session, evidence=planned), proxy, new_tasks, executor=executor)


@renamed_keywords(pool="candidate_set")
def propose(
    session: DesignSession,
    acquisition: str = "max_info",
    top_k: int = 1,
    num_candidates: int | None = None,
    seed: int | None = None,
    candidate_set: NDArray[np.float32] | None = None,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> acquire.Proposal:
    """The top-k next environments under the current posterior.

    The candidates are drawn from `candidate_set` (N, task_dim), the world's candidate set
    (`world.devel_tasks()`) when omitted; `pool=` (its name in ard-pp <= 0.1) still works, with a
    DeprecationWarning.

    Raises:
      ValueError: no observation yet (for posterior-based acquisitions), an unknown acquisition,
        or sizes out of range.
    """
    acquisition_config = session.config.acquisition
    if num_candidates is not None:
        acquisition_config = replace(acquisition_config, num_candidates=num_candidates)
    if session.posterior is None and acquisition in ("max_info", "violations"):
        raise ValueError("a proposal needs a posterior: update the session with at least one observation first")
    candidate_set = session.world.devel_tasks() if candidate_set is None else candidate_set
    key = session.key(_PROPOSAL) if seed is None else seed_key(seed)
    return acquire.propose(
        key,
        acquisition,
        session.posterior,
        session.world,
        session.config.planner,
        session.config.model,
        candidate_set,
        acquisition_config,
        top_k,
        progress,
        executor,
    )


def posterior_weight_samples(session: DesignSession, num_samples: int) -> NDArray[Any]:
    """Equal-weight draws of w (linear) from the posterior (num_samples, F)."""
    if session.posterior is None:
        raise ValueError("no posterior yet: update the session with at least one observation first")
    return np.exp(session.posterior.resample(session.key(_EVALUATION), num_samples))


def rationality_posterior(session: DesignSession) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(β grid (G,), p(β_g | data) (G,)) of a session whose model integrates β out
    (`ModelConfig.beta_prior`): where the designer's rationality went, given every draw."""
    from ard_pp.model import beta_posterior

    model = session.config.model
    if model.beta_prior is None:
        raise InvalidInputError("the session's β is fixed (ModelConfig.beta_prior is None)", "beta_prior")
    if session.posterior is None:
        raise ValueError("no posterior yet: update the session with at least one observation first")
    num_features = session.posterior.log_reward_weights.shape[-1]
    log_weights = np.asarray(session.posterior.log_reward_weights, np.float32).reshape(-1, num_features)
    log_importance = np.asarray(session.posterior.log_importance_weights, np.float64).ravel()
    log_importance = log_importance - np.logaddexp.reduce(log_importance)  # over every chain's draws
    probabilities = beta_posterior(
        jax.numpy.asarray(log_weights), jax.numpy.asarray(log_importance, np.float32), session.evidence.data(), model
    )
    betas, _ = model.beta_grid()
    return np.asarray(betas, np.float64), np.asarray(probabilities, np.float64)


def evaluate(
    session: DesignSession,
    reference: DeployReference,
    num_samples: int = 64,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> dict[str, Evaluation]:
    """Regret and violations of `num_samples` posterior draws and of the latest proxy."""
    samples = posterior_weight_samples(session, num_samples)
    world, planner = session.world, session.config.planner
    report = {"posterior": evaluate_weights(samples, reference, world, planner, progress, executor)}
    report["proxy"] = evaluate_weights(session.history[-1].proxy[None], reference, world, planner, executor=executor)
    return report
