"""The service's messages as the studio's JSON (schemas): one place that reads the wire types."""

from __future__ import annotations

import math
from collections.abc import Sequence

from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.ard.v1 import scene_pb2
from ard_pp_studio import schemas

BACKENDS = {"sir": pb.BACKEND_SIR, "smc": pb.BACKEND_SMC, "mcmc": pb.BACKEND_MCMC, "rwm": pb.BACKEND_RWM}
ACQUISITIONS = {
    "max_info": pb.ACQUISITION_MAX_INFO,
    "random": pb.ACQUISITION_RANDOM,
    "difficult": pb.ACQUISITION_DIFFICULT,
    "violations": pb.ACQUISITION_VIOLATIONS,
}
SHAPE_KINDS = {
    scene_pb2.SHAPE_KIND_RECT: "rect",
    scene_pb2.SHAPE_KIND_POLYGON: "polygon",
    scene_pb2.SHAPE_KIND_POLYLINE: "polyline",
    scene_pb2.SHAPE_KIND_CIRCLE: "circle",
    scene_pb2.SHAPE_KIND_TEXT: "text",
}
# A proposal's `targets`: the features whose relative spread is at least this share of the largest
# (at most MAX_TARGETS of them), so a near tie names both features and a clear winner only itself.
TARGET_SHARE = 0.8
MAX_TARGETS = 3


def finite(value: float) -> float:
    """JSON has no NaN: a NaN or infinity (unknown ESS, a degenerate spread) becomes 0."""
    return float(value) if math.isfinite(value) else 0.0


def world_info(world: pb.WorldInfo) -> schemas.WorldInfo:
    return schemas.WorldInfo(
        name=world.name,
        features=list(world.features),
        extra_features=list(world.extra_features),
        violation_names=list(world.violation_names),
        task_dim=world.task_dim,
        planners=list(world.planners),
        has_true_reward=world.has_true_reward,
        has_scene=world.has_scene,
        can_render=world.can_render,
        has_difficulty=world.has_difficulty,
        horizon=world.horizon,
    )


def acquisition_name(number: int) -> str:
    for name, value in ACQUISITIONS.items():
        if value == number:
            return name
    return "max_info" if number == pb.ACQUISITION_UNSPECIFIED else f"acquisition {number}"


def summary(posterior: pb.PosteriorSummary) -> schemas.PosteriorSummary:
    """UpdateBelief's posterior summary (log weights)."""
    return schemas.PosteriorSummary(
        features=[
            schemas.FeatureSummary(
                feature=row.feature,
                mean=finite(row.mean),
                sd=finite(row.sd),
                interval_low=finite(row.interval_low),
                interval_high=finite(row.interval_high),
                ess=finite(row.ess),
                weight_mean=finite(row.weight_mean),
            )
            for row in posterior.features
        ],
        interval_probability=posterior.interval_probability,
        num_observations=posterior.num_observations,
        warnings=list(posterior.warnings),
    )


def positions(flat: Sequence[float]) -> list[tuple[float, float]]:
    """(H + 1) * 2 row-major numbers -> H + 1 points [x, y]."""
    return [(float(flat[i]), float(flat[i + 1])) for i in range(0, len(flat) - 1, 2)]


def trajectory(environment_id: str, planned: pb.PlannedTrajectory) -> schemas.Trajectory:
    return schemas.Trajectory(
        environment_id=environment_id,
        label=planned.label,
        positions=positions(planned.positions),
        features={k: finite(v) for k, v in planned.features.items()},
        violations={k: finite(v) for k, v in planned.violations.items()},
        reward=finite(planned.reward),
    )


def spreads(response: pb.PlanTrajectoriesResponse) -> list[schemas.Spread]:
    return [
        schemas.Spread(
            feature=s.feature, mean=finite(s.mean), sd=finite(s.sd), relative_spread=finite(s.relative_spread)
        )
        for s in response.spreads
    ]


def targets(rows: Sequence[schemas.Spread]) -> list[str]:
    """The features the proposal is most likely to tell apart: the largest relative spreads (those
    within TARGET_SHARE of the largest, at most MAX_TARGETS); none when the draws agree everywhere."""
    ranked = sorted(rows, key=lambda s: s.relative_spread, reverse=True)
    if not ranked or ranked[0].relative_spread <= 0:
        return []
    top = ranked[0].relative_spread
    return [s.feature for s in ranked if s.relative_spread >= TARGET_SHARE * top][:MAX_TARGETS]


def proposal(result: pb.ProposeEnvironmentResult, reason: pb.PlanTrajectoriesResponse) -> schemas.Proposal:
    """The best proposal of a result, with its reason (PlanTrajectories of posterior draws on it)."""
    best = result.proposals[0]
    rows = spreads(reason)
    return schemas.Proposal(
        environment_id=best.environment_id,
        acquisition=acquisition_name(result.acquisition),
        score=finite(best.score),
        standard_error=finite(best.standard_error),
        version=result.version,
        samples=[trajectory(best.environment_id, t) for t in reason.trajectories],
        spreads=rows,
        targets=targets(rows),
    )


def answers(session: pb.Session) -> list[schemas.Answer]:
    return [
        schemas.Answer(
            version=u.version,
            environment_ids=list(u.environment_ids),
            proxy=dict(u.proxy),
            add_feature=u.add_feature,
        )
        for u in session.updates
    ]


def environments(session: pb.Session) -> list[schemas.KnownEnvironment]:
    return [schemas.KnownEnvironment(id=e.environment_id, task=list(e.environment.task)) for e in session.environments]


def mode(session: pb.Session) -> schemas.Mode:
    return "joint" if session.config.mode == pb.INFERENCE_MODE_JOINT else "independent"


def header(session: pb.Session, owner: str | None) -> schemas.DesignHeader:
    return schemas.DesignHeader(
        id=session.session_id,
        world=session.config.world,
        mode=mode(session),
        owner=owner,
        version=session.version,
        num_environments=len(session.environments),
        create_time=session.create_time.ToJsonString() if session.HasField("create_time") else "",
    )


def scene(message: scene_pb2.Scene) -> dict[str, object]:
    """scene.proto's Scene as JSON (kinds by their short names: "rect", "polygon", ...)."""
    return {
        "view": {"x": message.view.x, "y": message.view.y, "width": message.view.width, "height": message.view.height},
        "shapes": [
            {
                "kind": SHAPE_KINDS.get(shape.kind, "unknown"),
                "points": list(shape.points),
                "size": shape.size,
                "text": shape.text,
                "fill": shape.fill,
                "stroke": shape.stroke,
                "stroke_width": shape.stroke_width,
                "opacity": shape.opacity or 1.0,
                "label": shape.label,
                "track": list(shape.track),
                "dash": list(shape.dash),
            }
            for shape in message.shapes
        ],
        "horizon": message.horizon,
        "time_step": message.time_step,
        "agent_size": message.agent_size,
    }
