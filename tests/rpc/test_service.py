"""The service over a real channel: a whole design loop, every status code with its message, the
server staying healthy, idempotent retries, and a restart after SIGKILL that loses nothing."""

import os
import time

import grpc
import numpy as np
import pytest

from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.client import ArdClient
from tests.temporary_worlds import GATE_VARIABLE, register_worlds

from .server_helpers import ROOT, SMALL_SESSION, TRUE_PROXY, start_server


def status_of(call):
    with pytest.raises(grpc.RpcError) as error:
        call()
    return error.value.code(), error.value.details()


def test_health_and_reflection(client, server):
    assert client.healthy()
    from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

    stub = reflection_pb2_grpc.ServerReflectionStub(client.channel)
    responses = stub.ServerReflectionInfo(iter([reflection_pb2.ServerReflectionRequest(list_services="")]))
    names = {s.name for r in responses for s in r.list_services_response.service}
    assert "ard.v1.RewardDesignService" in names and "grpc.health.v1.Health" in names


def test_a_full_design_loop(client):
    session = client.create_session(**SMALL_SESSION)
    assert [e.environment_id for e in session.environments] == ["env-0", "env-1"]
    assert session.config.backend == pb.BACKEND_SIR and session.config.num_normalisers == 60
    answers = []
    for environments in (["env-0"], ["env-1"], [[0.5, -0.5, -0.16, 1.0, 0.1, -1.0]]):
        answers.append(client.update_belief(session.session_id, TRUE_PROXY, environments))
    assert [a.version for a in answers] == [1, 2, 3]
    assert [len(a.environments) for a in answers] == [1, 2, 3]  # joint mode accumulates
    summary = answers[-1].summary
    assert [f.feature for f in summary.features] == list(TRUE_PROXY)
    assert summary.interval_kind == pb.INTERVAL_KIND_EQUAL_TAILED and summary.interval_probability == 0.9
    assert all(f.interval_low <= f.mean <= f.interval_high for f in summary.features)

    progress = []
    result = client.propose_environment(session.session_id, top_k=2, on_progress=lambda d, t: progress.append((d, t)))
    assert len(result.proposals) == 2 and result.version == 3
    assert progress and progress[-1][0] == progress[-1][1]
    assert result.proposals[0].score >= result.proposals[1].score
    assert all(p.environment_id.startswith("env-") for p in result.proposals)

    evaluation = client.evaluate(session.session_id, {"w*": TRUE_PROXY}, num_posterior_samples=4, num_deploy_tasks=10)
    assert evaluation.num_tasks == 10
    assert evaluation.evaluations[0].mean_regret == pytest.approx(0.0, abs=1e-5)
    assert evaluation.evaluations[1].label == "posterior" and set(evaluation.evaluations[1].violations)

    png = client.render(result.proposals[0].environment_id, {"w*": TRUE_PROXY}, session_id=session.session_id)
    assert png[:4] == b"\x89PNG"
    posterior = client.get_posterior(session.session_id, include_netcdf=True)
    assert len(posterior.log_weights) == posterior.num_chains * posterior.num_draws * 6
    assert posterior.netcdf[:4] == b"\x89HDF"

    assert session.session_id in [s.session_id for s in client.list_sessions()]
    client.delete_session(session.session_id)
    code, message = status_of(lambda: client.get_session(session.session_id))
    assert code == grpc.StatusCode.NOT_FOUND and session.session_id in message


def test_a_session_plans_with_the_planner_it_names(client):
    """CreateSession echoes the session's planner preset (the world's default, by name, when it names
    none), and Evaluate plans with it: the regret served is the library's under that preset."""
    from ard_pp.env import make_world
    from ard_pp.env.highway import PRESETS
    from ard_pp.evaluate import build_deploy_reference, evaluate_weights
    from ard_pp.validation import weights_by_name

    unnamed = {k: v for k, v in SMALL_SESSION.items() if k != "planner"}
    assert client.create_session(**unnamed).config.planner == "screened-4x120"
    world = make_world("highway")
    proxy = {**TRUE_PROXY, "dist_objects": TRUE_PROXY["dist_objects"] * 0.01}  # forgets the cones
    regrets = {}
    for planner in ("quick", "paper"):
        session = client.create_session(**{**SMALL_SESSION, "planner": planner})
        assert client.get_session(session.session_id).config.planner == planner
        served = client.evaluate(session.session_id, {"proxy": proxy}, num_deploy_tasks=2).evaluations[0]
        reference = build_deploy_reference(world, PRESETS[planner], num_tasks=2)
        expected = evaluate_weights(weights_by_name(world, proxy)[None], reference, world, PRESETS[planner])
        assert served.mean_regret == pytest.approx(expected.mean_regret, rel=1e-4, abs=1e-6)
        regrets[planner] = served.mean_regret
    assert regrets["quick"] != pytest.approx(regrets["paper"], rel=1e-3, abs=1e-4), regrets


@pytest.fixture()
def observed(client):
    """A session with one acknowledged update."""
    session = client.create_session(**SMALL_SESSION)
    client.update_belief(session.session_id, TRUE_PROXY, ["env-0"])
    return session.session_id


@pytest.mark.parametrize(
    "change, message",
    [
        ({"environments": [[0.0] * 5]}, "must be 6 finite numbers"),
        ({"environments": [[float("nan")] * 6]}, "non-finite"),
        ({"environments": []}, "environment set is empty"),
        ({"environments": ["env-99"]}, "unknown environment id 'env-99'"),
        ({"proxy": {**TRUE_PROXY, "speed": float("nan")}}, "positive and finite"),
        ({"proxy": {**TRUE_PROXY, "speed": -1.0}}, "positive and finite"),
        ({"proxy": {**TRUE_PROXY, "jerk": 1.0}}, "unknown feature"),
        ({"proxy": {"speed": 1.0}}, "missing weight"),
        ({"add_feature": "teleport"}, "unknown feature(s) ['teleport']"),
    ],
)
def test_bad_updates_are_invalid_argument_and_change_nothing(client, observed, change, message):
    request = {"proxy": TRUE_PROXY, "environments": ["env-1"], **change}
    code, details = status_of(
        lambda: client.update_belief(
            observed, request["proxy"], request["environments"], add_feature=request.get("add_feature", "")
        )
    )
    assert code == grpc.StatusCode.INVALID_ARGUMENT
    assert message in details
    assert client.get_session(observed).version == 1
    assert client.healthy()


@pytest.mark.parametrize(
    "config, message",
    [
        ({"num_normalisers": 10**6}, "num_normalisers"),
        ({"backend": 9}, "unknown backend enum value 9"),
        ({"mode": 7}, "unknown mode enum value 7"),
        ({"features": ["dist_cars", "jerk"]}, "unknown feature"),
        ({"beta": -1.0}, "beta must be positive"),
        ({"prior_low": 5.0, "prior_high": 1.0}, "low < high"),
        ({"num_candidates": 5000}, "num_candidates"),
    ],
)
def test_bad_session_configs(client, config, message):
    code, details = status_of(lambda: client.create_session(**config))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and message in details


def test_bad_proposals(client, observed):
    with pytest.raises(ValueError, match="unknown acquisition 'thompson'"):
        client.propose_environment(observed, acquisition="thompson")  # the client knows the names
    code, details = status_of(lambda: client.propose_environment(observed, acquisition=99))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "unknown acquisition enum value 99" in details
    code, details = status_of(lambda: client.propose_environment(observed, num_candidates=4, top_k=9))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "top_k" in details


def test_not_found(client):
    code, details = status_of(lambda: client.update_belief("nope", TRUE_PROXY, [[0.0] * 6]))
    assert code == grpc.StatusCode.NOT_FOUND and "nope" in details


def test_proposal_before_any_observation_is_failed_precondition(client):
    session = client.create_session(**SMALL_SESSION)
    code, details = status_of(lambda: client.propose_environment(session.session_id))
    assert code == grpc.StatusCode.FAILED_PRECONDITION and "UpdateBelief" in details
    # Random needs no posterior.
    assert len(client.propose_environment(session.session_id, acquisition="random").proposals) == 1


def test_stale_version_is_aborted(client, observed):
    code, details = status_of(lambda: client.update_belief(observed, TRUE_PROXY, ["env-1"], expected_version=0))
    assert code == grpc.StatusCode.ABORTED and "expected version 0" in details and "at 1" in details
    assert client.update_belief(observed, TRUE_PROXY, ["env-1"], expected_version=1).version == 2


def test_retries_with_the_same_request_id_apply_once(client, observed):
    first = client.update_belief(observed, TRUE_PROXY, ["env-1"], request_id="retry-1")
    again = client.update_belief(observed, TRUE_PROXY, ["env-1"], request_id="retry-1")
    assert again.SerializeToString() == first.SerializeToString()
    assert client.get_session(observed).version == 2
    different = {**TRUE_PROXY, "speed": 9.0}
    code, details = status_of(lambda: client.update_belief(observed, different, ["env-1"], request_id="retry-1"))
    assert code == grpc.StatusCode.ALREADY_EXISTS and "retry-1" in details
    assert client.get_session(observed).version == 2


def test_oversized_messages_are_resource_exhausted(client, observed):
    huge = [[0.1] * 6] * 400_000  # ~20 MB, over the server's 16 MB limit
    code, details = status_of(lambda: client.update_belief(observed, TRUE_PROXY, huge))
    assert code == grpc.StatusCode.RESOURCE_EXHAUSTED and "larger than max" in details
    assert client.healthy() and client.get_session(observed).version == 1


def test_a_cancelled_proposal_is_cancelled_and_the_session_survives(client, observed):
    stream = client.propose_environment_stream(observed, num_candidates=64)
    next(iter(stream))  # the first progress event: the computation is under way
    stream.cancel()
    code, _ = status_of(lambda: [event for event in stream])
    assert code == grpc.StatusCode.CANCELLED
    assert client.healthy()
    assert len(client.propose_environment(observed).proposals) == 1  # the session is usable


def test_deadlines_are_honoured(client, observed):
    code, _ = status_of(lambda: client.propose_environment(observed, num_candidates=256, timeout=0.05))
    assert code == grpc.StatusCode.DEADLINE_EXCEEDED
    assert client.healthy()


def test_restart_after_sigkill_loses_nothing(tmp_path):
    db = str(tmp_path / "ard.sqlite")
    # No warm-up: compiling the default planner in the background is no part of a restart.
    first = start_server(db, "--warm-up", "none")
    try:
        with ArdClient(first.address) as client:
            session = client.create_session(**SMALL_SESSION).session_id
            answers = [client.update_belief(session, TRUE_PROXY, [e], request_id=f"u{e}") for e in ("env-0", "env-1")]
            updates = client.get_session(session).updates
            expected = client.propose_environment(session, top_k=2)
            stream = client.propose_environment_stream(session, num_candidates=64)
            next(iter(stream))
            first.kill()  # SIGKILL in the middle of a proposal stream
            with pytest.raises(grpc.RpcError):
                list(stream)
    finally:
        first.stop()
    second = start_server(db, "--warm-up", "none")
    try:
        with ArdClient(second.address) as client:
            restored = client.get_session(session)
            assert restored.config.planner == "quick"
            assert restored.version == 2
            assert [e.environment_id for e in restored.environments][:2] == ["env-0", "env-1"]
            # Loaded from storage, the session lists its updates as before (joint: every environment so far).
            assert list(restored.updates) == list(updates)
            assert [list(u.environment_ids) for u in updates] == [["env-0"], ["env-0", "env-1"]]
            # A retry of an acknowledged update answers from storage.
            again = client.update_belief(session, TRUE_PROXY, ["env-1"], request_id="uenv-1")
            assert again.SerializeToString() == answers[1].SerializeToString()
            proposal = client.propose_environment(session, top_k=2)
            assert [list(p.environment.task) for p in proposal.proposals] == [
                list(p.environment.task) for p in expected.proposals
            ]
            np.testing.assert_allclose(
                [p.score for p in proposal.proposals], [p.score for p in expected.proposals], rtol=1e-5
            )
    finally:
        second.stop()


def test_health_is_not_serving_until_the_worlds_named_for_warm_up_are_compiled(tmp_path):
    """`--warm-up WORLD` compiles that world's planner, not the highway's; ArdClient.healthy() is
    False until it is done (the process itself is SERVING and calls are answered meanwhile)."""
    from grpc_health.v1 import health_pb2, health_pb2_grpc

    gate = tmp_path / "gate"  # the gated world's planning waits for this file
    register_worlds(tmp_path / "plugins", {"gated-lavaland": "tests.temporary_worlds:GatedLavalandWorld"})
    path = os.pathsep.join(p for p in (str(tmp_path / "plugins"), ROOT, os.environ.get("PYTHONPATH")) if p)
    env = {**os.environ, "PYTHONPATH": path, GATE_VARIABLE: str(gate)}
    running = start_server(str(tmp_path / "ard.sqlite"), "--warm-up", "gated-lavaland", env=env)
    try:
        with ArdClient(running.address) as client:
            assert not client.healthy()
            process = health_pb2_grpc.HealthStub(client.channel).Check(health_pb2.HealthCheckRequest(service=""))
            assert process.status == health_pb2.HealthCheckResponse.SERVING
            assert list(client.list_sessions()) == []  # answered during the warm-up
            assert not client.healthy()
            gate.touch()
            assert client.wait_until_healthy(timeout=120)
        deadline = time.monotonic() + 10
        while "ready in" not in running.log() and time.monotonic() < deadline:
            time.sleep(0.1)  # the server's output is read by a thread
        log = running.log()
        assert "warm-up gated-lavaland)" in log  # the 'serving on' line says what it warms up
        assert "warm-up: exact planner of world gated-lavaland ready in" in log
        assert "world highway" not in log
    finally:
        running.stop()


def test_warm_up_flags():
    from ard_pp_service.app import settings_from_args

    assert settings_from_args([]).warm_up == ("highway",)  # the world of sessions that name none
    assert settings_from_args(["--warm-up", "lavaland", "--warm-up", "highway"]).warm_up == ("lavaland", "highway")
    assert settings_from_args(["--warm-up", "none"]).warm_up == settings_from_args(["--no-warmup"]).warm_up == ()
    with pytest.raises(SystemExit) as exit_status:
        settings_from_args(["--warm-up", "no-such-world"])
    assert exit_status.value.code == 2
