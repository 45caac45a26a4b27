"""Translation between the wire (protobuf), the schemas (pydantic) and library types: the one place
that knows all three."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from google.protobuf.timestamp_pb2 import Timestamp
from numpy.typing import NDArray

from ard_pp import design
from ard_pp.acquire import Proposal
from ard_pp.evaluate import Evaluation
from ard_pp.infer import Posterior
from ard_pp.scene import Scene
from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.enums import (
    ACQUISITIONS,
    BACKENDS,
    BETA_PRIOR_SHAPES,
    DEPLOY_BASELINES,
    DEPLOY_KINDS,
    DEPLOY_SCALES,
    MODES,
    from_wire,
    to_wire,
)
from ard_pp_service.errors import InvalidArgument
from ard_pp_service.scenes import scene_message
from ard_pp_service.schemas import (
    MAX_ID_LENGTH,
    BetaPriorSpec,
    DeploymentSpec,
    EnvironmentSpec,
    EvaluateSpec,
    PlanSpec,
    ProposeSpec,
    RenderSpec,
    SessionSpec,
    UpdateSpec,
)
from ard_pp_service.sessions import DeploymentResult, EnvironmentRef, LiveSession, PlannedSet, WorldSummary
from ard_pp_service.summaries import FeatureRow, Summary, summary_rows  # noqa: F401  (FeatureRow: re-exported)


def session_spec(config: pb.SessionConfig) -> SessionSpec:
    """A SessionConfig with unset fields (zero sizes, UNSPECIFIED enums) replaced by defaults, validated.

    Raises:
      InvalidArgument: an unknown enum number (at `config.backend` / `config.mode`).
      pydantic.ValidationError: the schema's refusals (their paths relative to `config`).
    """
    given: dict[str, Any] = {  # values of several types, validated by the schema
        "world": config.world or None,
        "features": tuple(config.features) or None,
        "prior_low": config.prior_low if config.HasField("prior_low") else None,
        "prior_high": config.prior_high if config.HasField("prior_high") else None,
        "backend": from_wire(BACKENDS, config.backend, "backend", "config.backend"),
        "mode": from_wire(MODES, config.mode, "mode", "config.mode"),
        "num_particles": config.num_particles or None,
        "num_normalisers": config.num_normalisers or None,
        "num_candidates": config.num_candidates or None,
        "num_proposal_particles": config.num_proposal_particles or None,
        "beta": config.beta if config.HasField("beta") else None,
        "seed": config.seed,
        "initial_environments": tuple(tuple(e.task) for e in config.initial_environments),
        "rejuvenation_steps": config.rejuvenation_steps if config.HasField("rejuvenation_steps") else None,
        "planner": config.planner or None,
        "beta_prior": beta_prior_given(config.beta_prior) if config.HasField("beta_prior") else None,
    }
    return SessionSpec(**{k: v for k, v in given.items() if v is not None})


def beta_prior_given(prior: pb.BetaPrior) -> dict[str, Any]:
    """The fields a BetaPrior message sets (the schema fills in the rest)."""
    given: dict[str, Any] = {
        "decades": prior.decades if prior.HasField("decades") else None,
        "num_points": prior.num_points if prior.HasField("num_points") else None,
        "shape": from_wire(BETA_PRIOR_SHAPES, prior.shape, "shape", "config.beta_prior.shape"),
        "log10_sd": prior.log10_sd if prior.HasField("log10_sd") else None,
        "decades_above": prior.decades_above if prior.HasField("decades_above") else None,
    }
    return {k: v for k, v in given.items() if v is not None}


def beta_prior_message(spec: BetaPriorSpec | None) -> pb.BetaPrior | None:
    if spec is None:
        return None
    return pb.BetaPrior(
        decades=spec.decades,
        num_points=spec.num_points,
        shape=to_wire(BETA_PRIOR_SHAPES, spec.shape, "shape"),
        log10_sd=spec.log10_sd,
        decades_above=spec.decades_above,
    )


def session_message(live: LiveSession) -> pb.Session:
    spec = live.spec
    config = pb.SessionConfig(
        world=spec.world,
        features=list(spec.features),
        prior_low=spec.prior_low,
        prior_high=spec.prior_high,
        backend=to_wire(BACKENDS, spec.backend, "backend"),
        mode=to_wire(MODES, spec.mode, "mode"),
        num_particles=spec.num_particles,
        num_normalisers=spec.num_normalisers,
        num_candidates=spec.num_candidates,
        num_proposal_particles=spec.num_proposal_particles,
        beta=spec.beta,
        seed=spec.seed,
        initial_environments=[pb.Environment(task=list(t)) for t in spec.initial_environments],
        rejuvenation_steps=spec.rejuvenation_steps,
        planner=spec.planner,
        beta_prior=beta_prior_message(spec.beta_prior),
    )
    return pb.Session(
        session_id=live.session_id,
        config=config,
        version=live.version,
        features=list(live.features),
        environments=known_environments(live.environments),
        create_time=timestamp(live.create_time),
        updates=[
            pb.SessionUpdate(
                version=u.version, proxy=u.proxy, environment_ids=list(u.environment_ids), add_feature=u.add_feature
            )
            for u in live.updates
        ],
    )


def timestamp(rfc3339: str) -> Timestamp:
    """A stored RFC 3339 time ("2026-12-13T13:00:00Z") as a protobuf Timestamp."""
    stamp = Timestamp()
    stamp.FromJsonString(rfc3339)
    return stamp


def known_environments(rows: Iterable[tuple[str | None, Iterable[float]]]) -> list[pb.KnownEnvironment]:
    return [pb.KnownEnvironment(environment_id=i, environment=pb.Environment(task=list(t))) for i, t in rows]


def environment_refs(refs: Iterable[pb.EnvironmentRef], field: str = "environments") -> list[EnvironmentRef]:
    """The references of repeated field `field`, in order.

    Raises:
      InvalidArgument: a reference that sets neither (at `field[i]`).
    """
    out: list[EnvironmentRef] = []
    for i, ref in enumerate(refs):
        kind = ref.WhichOneof("ref")
        if kind == "environment_id":
            if len(ref.environment_id) > MAX_ID_LENGTH:
                raise InvalidArgument(
                    f"environment ids have at most {MAX_ID_LENGTH} characters, got {len(ref.environment_id)}",
                    f"{field}[{i}].environment_id",
                )
            out.append(("id", ref.environment_id))
        elif kind == "environment":
            out.append(("task", list(ref.environment.task)))
        else:
            raise InvalidArgument("an environment reference must set environment or environment_id", f"{field}[{i}]")
    return out


def update_spec(request: pb.UpdateBeliefRequest, tasks: tuple[tuple[float, ...], ...]) -> UpdateSpec:
    return UpdateSpec(proxy=dict(request.proxy), tasks=tasks, add_feature=request.add_feature)


def update_response(
    live: LiveSession,
    state: design.DesignSession,
    environment_set: NDArray[Any],
    version: int,
    summary: Summary | None = None,
) -> pb.UpdateBeliefResponse:
    """UpdateBelief's reply; `summary`: the posterior's rows and warnings where they were computed
    already (by the computing process), else computed here."""
    posterior = state.posterior
    assert posterior is not None  # an update always infers one
    rows, warnings = summary if summary is not None else summary_rows(posterior)
    summary = pb.PosteriorSummary(
        features=[pb.FeatureSummary(**row) for row in rows],
        interval_kind=pb.INTERVAL_KIND_EQUAL_TAILED,
        interval_probability=0.9,
        backend=to_wire(BACKENDS, posterior.backend, "backend"),
        num_observations=posterior.num_observations,
        warnings=warnings,
    )
    ids = [(live.environment_id(task), [float(x) for x in task]) for task in environment_set]
    return pb.UpdateBeliefResponse(
        version=version,
        summary=summary,
        evidence_increment=float(state.history[-1].log_evidence_increment),
        environments=known_environments(ids),
    )


def propose_spec(request: pb.ProposeEnvironmentRequest, live: LiveSession) -> ProposeSpec:
    return ProposeSpec(
        acquisition=from_wire(ACQUISITIONS, request.acquisition, "acquisition", "acquisition") or "max_info",
        num_candidates=request.num_candidates or live.spec.num_candidates,
        top_k=request.top_k or 1,
        seed=request.seed if request.HasField("seed") else None,
    )


def propose_result(live: LiveSession, proposal: Proposal, version: int) -> pb.ProposeEnvironmentResult:
    return pb.ProposeEnvironmentResult(
        proposals=[
            pb.Proposal(
                environment_id=live.environment_id(task),
                environment=pb.Environment(task=[float(x) for x in task]),
                score=float(score),
                standard_error=float(error),
            )
            for task, score, error in zip(proposal.tasks, proposal.scores, proposal.standard_errors)
        ],
        acquisition=to_wire(ACQUISITIONS, proposal.acquisition, "acquisition"),
        version=version,
    )


def posterior_response(
    live: LiveSession, posterior: Posterior, netcdf: bytes, rationality: tuple[NDArray[Any], NDArray[Any]] | None = None
) -> pb.GetPosteriorResponse:
    """GetPosterior's reply; `rationality`: (β grid, p(β | data)) where the session integrates β out."""
    betas, probabilities = rationality if rationality is not None else ((), ())
    return pb.GetPosteriorResponse(
        beta_grid=[float(b) for b in betas],
        beta_posterior=[float(p) for p in probabilities],
        features=list(posterior.features),
        num_chains=posterior.log_reward_weights.shape[0],
        num_draws=posterior.log_reward_weights.shape[1],
        log_weights=np.asarray(posterior.log_reward_weights, np.float64).ravel().tolist(),
        log_particle_weights=np.asarray(posterior.log_importance_weights, np.float64).ravel().tolist(),
        netcdf=netcdf,
        version=live.version,
        backend=to_wire(BACKENDS, posterior.backend, "backend"),
    )


def evaluate_spec(request: pb.EvaluateRequest) -> EvaluateSpec:
    weights = tuple((w.label or f"weights {i}", dict(w.weights)) for i, w in enumerate(request.weights))
    given: dict[str, Any] = {  # values of several types, validated by the schema
        "weights": weights,
        "num_posterior_samples": request.num_posterior_samples,
        "num_deploy_tasks": request.num_deploy_tasks or None,
        "tasks": tuple(tuple(e.task) for e in request.environments),
    }
    return EvaluateSpec(**{k: v for k, v in given.items() if v is not None})


def render_spec(request: pb.RenderRequest) -> RenderSpec:
    """A RenderRequest, validated (before any work).

    Raises:
      InvalidArgument, pydantic.ValidationError: at the request's field paths.
    """
    ref = request.environment
    kind = ref.WhichOneof("ref") if request.HasField("environment") else None
    return RenderSpec(
        session_id=request.session_id,
        environment_id=ref.environment_id if kind == "environment_id" else "",
        task=tuple(ref.environment.task) if kind == "environment" else None,
        weights=tuple((w.label, dict(w.weights)) for w in request.weights),
        title=request.title,
    )


def evaluate_response(results: Sequence[tuple[str, Evaluation]], num_tasks: int) -> pb.EvaluateResponse:
    return pb.EvaluateResponse(
        evaluations=[
            pb.Evaluation(label=label, mean_regret=e.mean_regret, violations=e.violations) for label, e in results
        ],
        num_tasks=num_tasks,
    )


def finite_or_nan(value: float) -> float:
    return value if math.isfinite(value) else float("nan")


def environment_spec(
    request: pb.GetSceneRequest | pb.PlanTrajectoriesRequest | pb.PlanDeploymentRequest,
) -> EnvironmentSpec:
    """A request's required `environment` (by id or by value), validated."""
    ref = request.environment
    kind = ref.WhichOneof("ref") if request.HasField("environment") else None
    return EnvironmentSpec(
        environment_id=ref.environment_id if kind == "environment_id" else "",
        task=tuple(ref.environment.task) if kind == "environment" else None,
    )


def plan_spec(request: pb.PlanTrajectoriesRequest) -> PlanSpec:
    """A PlanTrajectoriesRequest, validated (before any work).

    Raises:
      InvalidArgument, pydantic.ValidationError: at the request's field paths.
    """
    environment = environment_spec(request)
    return PlanSpec(
        environment=environment,
        weights=tuple((w.label or f"weights {i}", dict(w.weights)) for i, w in enumerate(request.weights)),
        num_posterior_samples=request.num_posterior_samples,
        seed=request.seed if request.HasField("seed") else None,
    )


def scene_response(scene: Scene) -> pb.GetSceneResponse:
    return pb.GetSceneResponse(scene=scene_message(scene))


def plan_response(planned: PlannedSet) -> pb.PlanTrajectoriesResponse:
    trajectories = []
    for i, (label, weights) in enumerate(planned.labelled_weights):
        features = planned.features[i]
        trajectories.append(
            pb.PlannedTrajectory(
                label=label,
                weights=dict(zip(planned.feature_names, map(float, weights))),
                features=dict(zip(planned.feature_names, map(float, features))),
                violations={name: float(counts[i]) for name, counts in planned.violations.items()},
                reward=float(np.dot(np.asarray(weights, np.float64), np.asarray(features, np.float64))),
                positions=planned.positions[i].ravel().tolist() if planned.positions is not None else [],
            )
        )
    return pb.PlanTrajectoriesResponse(
        trajectories=trajectories,
        spreads=[pb.FeatureSpread(**row._asdict()) for row in planned.spreads],
        version=planned.version,
        compute_ms=planned.compute_ms,
    )


def list_worlds_response(worlds: Sequence[WorldSummary]) -> pb.ListWorldsResponse:
    return pb.ListWorldsResponse(worlds=[pb.WorldInfo(**w._asdict()) for w in worlds])


def deployment_spec(request: pb.PlanDeploymentRequest) -> DeploymentSpec:
    """A PlanDeploymentRequest with unset fields replaced by defaults, validated (before any work).

    Raises:
      InvalidArgument, pydantic.ValidationError: at the request's field paths (`objective.cvar_alpha`).
    """
    environment = environment_spec(request)
    objective = request.objective
    given: dict[str, Any] = {  # values of several types, validated by the schema
        "kind": from_wire(DEPLOY_KINDS, objective.kind, "deployment objective kind", "objective.kind"),
        "baseline": from_wire(DEPLOY_BASELINES, objective.baseline, "baseline", "objective.baseline"),
        "scale": from_wire(DEPLOY_SCALES, objective.scale, "scale", "objective.scale"),
        "temperature": objective.temperature if objective.HasField("temperature") else None,
        "broil_lambda": objective.broil_lambda if objective.HasField("broil_lambda") else None,
        "cvar_alpha": objective.cvar_alpha if objective.HasField("cvar_alpha") else None,
        "num_samples": request.num_samples or None,
        "seed": request.seed if request.HasField("seed") else None,
    }
    return DeploymentSpec(environment=environment, **{k: v for k, v in given.items() if v is not None})


def deployment_response(result: DeploymentResult) -> pb.PlanDeploymentResponse:
    plan, objective = result.plan, result.objective
    controls, states = np.asarray(plan.controls, np.float64), np.asarray(plan.states, np.float64)
    return pb.PlanDeploymentResponse(
        controls=controls.ravel().tolist(),
        control_dim=controls.shape[-1] if controls.ndim > 1 else 1,
        states=states.ravel().tolist(),
        state_dim=states.shape[-1] if states.ndim > 1 else 1,
        features=dict(zip(result.feature_names, map(float, np.asarray(plan.features, np.float64)))),
        violations={name: float(count) for name, count in plan.violations.items()},
        value=float(plan.value),
        solver=plan.solver,
        num_samples=result.num_samples,
        objective=pb.DeployObjective(
            kind=to_wire(DEPLOY_KINDS, objective.kind, "deployment objective kind"),
            baseline=to_wire(DEPLOY_BASELINES, objective.baseline, "baseline"),
            scale=to_wire(DEPLOY_SCALES, objective.scale, "scale"),
            temperature=objective.temperature,
            broil_lambda=objective.broil_lambda,
            cvar_alpha=objective.cvar_alpha,
        ),
        version=result.version,
        positions=result.positions.ravel().tolist() if result.positions is not None else [],
        compute_ms=result.compute_ms,
    )
