"""A small Python client of the ard.v1 service.

from ard_pp_service.client import ArdClient
with ArdClient("127.0.0.1:50051") as client:
    session = client.create_session(num_normalisers=1000, mode="joint")  # any SessionConfig field: planner="quick", ...
    answer = client.update_belief(session.session_id, proxy, [task])
    result = client.propose_environment(session.session_id, top_k=3)
    worlds = client.list_worlds()  # what CreateSession's world may be, with features and planner presets
    scene = client.get_scene(session.session_id, "env-0")  # vector shapes, where the world has a scene
    plans = client.plan_trajectories(session.session_id, "env-0", {"proxy": proxy}, num_posterior_samples=8)
    plan = client.plan_deployment(session.session_id, "env-0", "worst_case", num_samples=32)
    card = client.export_reward_card(session.session_id, "out/card")  # reward_card.json + posterior.nc
    card = load_reward_card("out/card/reward_card.json")  # a robot stack's way in (no server needed)
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.ard.v1 import ard_pb2_grpc, scene_pb2
from ard_pp_service.enums import ACQUISITIONS, BACKENDS, DEPLOY_BASELINES, DEPLOY_KINDS, DEPLOY_SCALES, MODES, to_wire

if TYPE_CHECKING:  # imported where used: the studio's client imports this module, not the library
    from ard_pp_service.reward_card import RewardCard

# The name health checking reports the service under (NOT_SERVING while the server warms up).
SERVICE_NAME = pb.DESCRIPTOR.services_by_name["RewardDesignService"].full_name


class ProposalStream(Protocol):
    """The ProposeEnvironment call: its events, and `cancel()` (grpc ships no type information)."""

    def __iter__(self) -> Iterator[pb.ProposeEnvironmentResponse]: ...

    def __next__(self) -> pb.ProposeEnvironmentResponse: ...

    def cancel(self) -> bool: ...


def field_violations(error: grpc.RpcError) -> list[tuple[str, str]]:
    """The (field, description) pairs of an INVALID_ARGUMENT's google.rpc.BadRequest ([] if none)."""
    from google.rpc import error_details_pb2, status_pb2

    for key, value in error.trailing_metadata() or ():
        if key == "grpc-status-details-bin":
            status = status_pb2.Status.FromString(value)
            rows: list[tuple[str, str]] = []
            for detail in status.details:
                bad_request = error_details_pb2.BadRequest()
                if detail.Unpack(bad_request):
                    rows.extend((v.field, v.description) for v in bad_request.field_violations)
            return rows
    return []


def load_reward_card(path: str | Path) -> RewardCard:
    """A reward card from its JSON file, validated (`ard_pp_service.reward_card.RewardCard.load`); its
    `load_samples()` reads the posterior's draws (ArviZ) after checking their sha256."""
    from ard_pp_service.reward_card import RewardCard

    return RewardCard.load(path)


def environment_ref(environment: str | Sequence[float]) -> pb.EnvironmentRef:
    """An environment id ("env-3") or a task vector as a reference."""
    if isinstance(environment, str):
        return pb.EnvironmentRef(environment_id=environment)
    return pb.EnvironmentRef(environment=pb.Environment(task=[float(x) for x in environment]))


class ArdClient:
    """Blocking client; every call takes an optional `timeout` (seconds) as its deadline."""

    def __init__(
        self,
        address: str,
        token: str | None = None,
        root_certificates: bytes | None = None,
        max_message_bytes: int = 64 * 1024 * 1024,
    ) -> None:
        options = [
            ("grpc.max_receive_message_length", max_message_bytes),
            ("grpc.max_send_message_length", max_message_bytes),
        ]
        if root_certificates is not None:
            self.channel = grpc.secure_channel(
                address, grpc.ssl_channel_credentials(root_certificates), options=options
            )
        else:
            self.channel = grpc.insecure_channel(address, options=options)
        self.stub = ard_pb2_grpc.RewardDesignServiceStub(self.channel)
        self.metadata = (("authorization", f"Bearer {token}"),) if token else ()

    def __enter__(self) -> ArdClient:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def close(self) -> None:
        self.channel.close()

    def healthy(self, timeout: float = 5.0) -> bool:
        """Whether the RewardDesignService reports SERVING (standard health checking).

        False while the server warms up (`ard serve --warm-up`): calls are answered then, only
        slower. The process itself (health service "") is SERVING from the start.
        """
        response = health_pb2_grpc.HealthStub(self.channel).Check(
            health_pb2.HealthCheckRequest(service=SERVICE_NAME), timeout=timeout
        )
        return bool(response.status == health_pb2.HealthCheckResponse.SERVING)

    def wait_until_healthy(self, timeout: float = 300.0, poll_s: float = 0.2) -> bool:
        """Poll `healthy()` until it is True (returns True) or `timeout` seconds pass (False)."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                if self.healthy(timeout=max(0.1, min(5.0, deadline - time.monotonic()))):
                    return True
            except grpc.RpcError as error:  # the server may still be binding its port
                if error.code() != grpc.StatusCode.UNAVAILABLE:
                    raise
            if time.monotonic() >= deadline:
                return False
            time.sleep(poll_s)

    def create_session(self, timeout: float | None = None, **config: Any) -> pb.Session:
        """Create a session; `config` holds SessionConfig fields (backend and mode also as names:
        backend="smc", mode="joint")."""
        environments = [pb.Environment(task=list(t)) for t in config.pop("initial_environments", [])]
        if "backend" in config:
            config["backend"] = to_wire(BACKENDS, config["backend"], "backend")
        if "mode" in config:
            config["mode"] = to_wire(MODES, config["mode"], "mode")
        request = pb.CreateSessionRequest(config=pb.SessionConfig(initial_environments=environments, **config))
        response: pb.CreateSessionResponse = self.stub.CreateSession(request, metadata=self.metadata, timeout=timeout)
        return response.session

    def get_session(self, session_id: str, timeout: float | None = None) -> pb.Session:
        response: pb.GetSessionResponse = self.stub.GetSession(
            pb.GetSessionRequest(session_id=session_id), metadata=self.metadata, timeout=timeout
        )
        return response.session

    def list_sessions(self, timeout: float | None = None, page_size: int = 0) -> list[pb.Session]:
        """Every session visible to this client's token (all pages)."""
        sessions: list[pb.Session] = []
        token = ""
        while True:
            request = pb.ListSessionsRequest(page_size=page_size, page_token=token)
            page: pb.ListSessionsResponse = self.stub.ListSessions(request, metadata=self.metadata, timeout=timeout)
            sessions.extend(page.sessions)
            token = page.next_page_token
            if not token:
                return sessions

    def delete_session(self, session_id: str, timeout: float | None = None) -> None:
        self.stub.DeleteSession(pb.DeleteSessionRequest(session_id=session_id), metadata=self.metadata, timeout=timeout)

    def update_belief(
        self,
        session_id: str,
        proxy: Mapping[str, float],
        environments: Iterable[str | Sequence[float]],
        add_feature: str = "",
        request_id: str | None = None,
        expected_version: int | None = None,
        timeout: float | None = None,
    ) -> pb.UpdateBeliefResponse:
        request = pb.UpdateBeliefRequest(
            session_id=session_id,
            proxy={k: float(v) for k, v in proxy.items()},
            environments=[environment_ref(e) for e in environments],
            add_feature=add_feature,
            request_id=request_id if request_id is not None else uuid.uuid4().hex,
        )
        if expected_version is not None:
            request.expected_version = expected_version
        response: pb.UpdateBeliefResponse = self.stub.UpdateBelief(request, metadata=self.metadata, timeout=timeout)
        return response

    def propose_environment_stream(
        self,
        session_id: str,
        acquisition: str | int = "max_info",
        num_candidates: int = 0,
        top_k: int = 1,
        seed: int | None = None,
        timeout: float | None = None,
    ) -> ProposalStream:
        """The raw event stream (a cancellable grpc call: `.cancel()`)."""
        request = pb.ProposeEnvironmentRequest(
            session_id=session_id,
            acquisition=to_wire(ACQUISITIONS, acquisition, "acquisition"),
            num_candidates=num_candidates,
            top_k=top_k,
        )
        if seed is not None:
            request.seed = seed
        stream: ProposalStream = self.stub.ProposeEnvironment(request, metadata=self.metadata, timeout=timeout)
        return stream

    def propose_environment(
        self,
        session_id: str,
        acquisition: str | int = "max_info",
        num_candidates: int = 0,
        top_k: int = 1,
        seed: int | None = None,
        on_progress: Callable[[int, int], None] | None = None,
        timeout: float | None = None,
    ) -> pb.ProposeEnvironmentResult:
        for event in self.propose_environment_stream(session_id, acquisition, num_candidates, top_k, seed, timeout):
            if event.HasField("progress") and on_progress is not None:
                on_progress(event.progress.done, event.progress.total)
            elif event.HasField("result"):
                return event.result
        raise RuntimeError("the proposal stream ended without a result")

    def get_posterior(
        self, session_id: str, include_netcdf: bool = False, timeout: float | None = None
    ) -> pb.GetPosteriorResponse:
        request = pb.GetPosteriorRequest(session_id=session_id, include_netcdf=include_netcdf)
        response: pb.GetPosteriorResponse = self.stub.GetPosterior(request, metadata=self.metadata, timeout=timeout)
        return response

    def evaluate(
        self,
        session_id: str,
        weights: Mapping[str, Mapping[str, float]] | None = None,
        num_posterior_samples: int = 0,
        num_deploy_tasks: int = 0,
        timeout: float | None = None,
    ) -> pb.EvaluateResponse:
        request = pb.EvaluateRequest(
            session_id=session_id,
            weights=[pb.Weights(label=label, weights=dict(w)) for label, w in (weights or {}).items()],
            num_posterior_samples=num_posterior_samples,
            num_deploy_tasks=num_deploy_tasks,
        )
        response: pb.EvaluateResponse = self.stub.Evaluate(request, metadata=self.metadata, timeout=timeout)
        return response

    def render(
        self,
        environment: str | Sequence[float],
        weights: Mapping[str, Mapping[str, float]] | None = None,
        session_id: str = "",
        title: str = "",
        timeout: float | None = None,
    ) -> bytes:
        request = pb.RenderRequest(
            session_id=session_id,
            environment=environment_ref(environment),
            weights=[pb.Weights(label=label, weights=dict(w)) for label, w in (weights or {}).items()],
            title=title,
        )
        response: pb.RenderResponse = self.stub.Render(request, metadata=self.metadata, timeout=timeout)
        return response.png

    def list_worlds(self, timeout: float | None = None) -> list[pb.WorldInfo]:
        """The server's installed worlds (features, sizes, planner presets with the default first, optional parts)."""
        response: pb.ListWorldsResponse = self.stub.ListWorlds(
            pb.ListWorldsRequest(), metadata=self.metadata, timeout=timeout
        )
        return list(response.worlds)

    def get_scene(
        self, session_id: str, environment: str | Sequence[float], timeout: float | None = None
    ) -> scene_pb2.Scene:
        """An environment of the session's world as vector shapes."""
        request = pb.GetSceneRequest(session_id=session_id, environment=environment_ref(environment))
        response: pb.GetSceneResponse = self.stub.GetScene(request, metadata=self.metadata, timeout=timeout)
        return response.scene

    def plan_trajectories(
        self,
        session_id: str,
        environment: str | Sequence[float],
        weights: Mapping[str, Mapping[str, float]] | None = None,
        num_posterior_samples: int = 0,
        seed: int | None = None,
        timeout: float | None = None,
    ) -> pb.PlanTrajectoriesResponse:
        """Plan labelled weights (label -> feature -> weight) and posterior draws on one environment."""
        request = pb.PlanTrajectoriesRequest(
            session_id=session_id,
            environment=environment_ref(environment),
            weights=[pb.Weights(label=label, weights=dict(w)) for label, w in (weights or {}).items()],
            num_posterior_samples=num_posterior_samples,
        )
        if seed is not None:
            request.seed = seed
        response: pb.PlanTrajectoriesResponse = self.stub.PlanTrajectories(
            request, metadata=self.metadata, timeout=timeout
        )
        return response

    def plan_deployment(
        self,
        session_id: str,
        environment: str | Sequence[float],
        kind: str | int = "mean",
        baseline: str | int = "optimum",
        temperature: float | None = None,
        broil_lambda: float | None = None,
        cvar_alpha: float | None = None,
        num_samples: int = 0,
        seed: int | None = None,
        timeout: float | None = None,
        scale: str | int = "none",
    ) -> pb.PlanDeploymentResponse:
        """The deployment plan of one environment under an objective (docs/deploy.md) over
        `num_samples` posterior draws (0: the service's default); unset parameters take the
        service's defaults. `scale="designer"`: the draws in units of the approved behaviour."""
        objective = pb.DeployObjective(
            kind=to_wire(DEPLOY_KINDS, kind, "kind"),
            baseline=to_wire(DEPLOY_BASELINES, baseline, "baseline"),
            scale=to_wire(DEPLOY_SCALES, scale, "scale"),
        )
        for name, value in (("temperature", temperature), ("broil_lambda", broil_lambda), ("cvar_alpha", cvar_alpha)):
            if value is not None:
                setattr(objective, name, value)
        request = pb.PlanDeploymentRequest(
            session_id=session_id,
            environment=environment_ref(environment),
            objective=objective,
            num_samples=num_samples,
        )
        if seed is not None:
            request.seed = seed
        response: pb.PlanDeploymentResponse = self.stub.PlanDeployment(request, metadata=self.metadata, timeout=timeout)
        return response

    def export_reward_card(self, session_id: str, out_dir: str | Path, timeout: float | None = None) -> RewardCard:
        """Write the session's reward card (reward_card.json) and its posterior draws (the netCDF
        file it names) into `out_dir`; returns the card, validated as a robot stack loads it."""
        response: pb.ExportRewardCardResponse = self.stub.ExportRewardCard(
            pb.ExportRewardCardRequest(session_id=session_id), metadata=self.metadata, timeout=timeout
        )
        from ard_pp_service.reward_card import RewardCard

        card = RewardCard.model_validate_json(response.card_json)
        if card.posterior.samples.file != response.netcdf_file_name:
            raise RuntimeError(
                f"the card names {card.posterior.samples.file!r}, the reply {response.netcdf_file_name!r}"
            )
        return load_reward_card(card.write(out_dir, response.netcdf))
