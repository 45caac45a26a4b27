"""The wire contract as a new client meets it: explicit presence, 64-bit seeds, echoed values cut
short, INTERNAL for our bugs, validation before computing, enums and pagination."""

import time

import grpc
import pytest

from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.errors import InvalidArgument, NotFound
from ard_pp_service.handlers import status_of as server_status_of

from .server_helpers import SMALL_SESSION, TRUE_PROXY

HUGE = "x" * 100_000


def status_of(call):
    with pytest.raises(grpc.RpcError) as error:
        call()
    return error.value.code(), error.value.details()


def test_zero_is_a_value_where_zero_means_something(client):
    zeros = {"rejuvenation_steps": 0, "prior_low": -3.0, "prior_high": 0.0}
    plain_sir = client.create_session(**{**SMALL_SESSION, **zeros})
    assert plain_sir.config.rejuvenation_steps == 0  # the paper's SIR, not silently 10
    assert plain_sir.config.prior_high == 0.0
    defaults = client.create_session(**{k: v for k, v in SMALL_SESSION.items() if k != "rejuvenation_steps"})
    assert defaults.config.rejuvenation_steps == 10 and defaults.config.beta == pytest.approx(0.1)
    code, message = status_of(lambda: client.create_session(**{**SMALL_SESSION, "beta": 0.0}))
    with pytest.raises(ValueError, match="unknown backend 'vi'"):
        client.create_session(backend="vi")  # the client knows the names
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "beta must be positive" in message


def test_every_uint64_seed_is_accepted_and_distinct(client):
    config = {k: v for k, v in SMALL_SESSION.items() if k != "seed"}
    proposals = {}
    for seed in (1, 2**32 + 1, 2**63, 2**64 - 1):
        session = client.create_session(**config, seed=seed)
        assert session.config.seed == seed
        result = client.propose_environment(session.session_id, acquisition="random", top_k=4, num_candidates=4)
        proposals[seed] = [tuple(p.environment.task) for p in result.proposals]
    assert len({tuple(v) for v in proposals.values()}) == 4  # 2^32 + 1 is not seed 1 again
    session = client.create_session(**SMALL_SESSION)
    result = client.propose_environment(session.session_id, acquisition="random", seed=2**64 - 1)
    assert len(result.proposals) == 1


def test_long_request_values_are_cut_short_in_messages(client):
    session = client.create_session(**SMALL_SESSION).session_id
    cases = [
        lambda: client.get_session(HUGE),
        lambda: client.create_session(world=HUGE),
        lambda: client.create_session(**{**SMALL_SESSION, "features": [HUGE]}),
        lambda: client.update_belief(session, {**TRUE_PROXY, HUGE: 1.0}, ["env-0"]),
        lambda: client.update_belief(session, TRUE_PROXY, [HUGE]),
        lambda: client.update_belief(session, TRUE_PROXY, ["env-0"], request_id=HUGE),
    ]
    for call in cases:
        code, message = status_of(call)
        assert code == grpc.StatusCode.INVALID_ARGUMENT, message[:200]  # not RESOURCE_EXHAUSTED
        assert len(message) < 2500


def test_messages_keep_their_closing_quote(client):
    code, message = status_of(lambda: client.get_session("nope"))
    assert code == grpc.StatusCode.NOT_FOUND and message == "no session 'nope'"


def test_our_bugs_are_internal_and_the_callers_mistakes_are_not():
    assert server_status_of(KeyError("features"))[0] == grpc.StatusCode.INTERNAL
    assert server_status_of(RuntimeError("shapes (3,) and (4,) not aligned"))[0] == grpc.StatusCode.INTERNAL
    # ValueErrors are the caller's (the library raises them for bad input): test_wire_errors.py.
    code, message = server_status_of(ZeroDivisionError("division by zero"))
    assert code == grpc.StatusCode.INTERNAL and "ZeroDivisionError" in message
    assert server_status_of(InvalidArgument("bad"))[0] == grpc.StatusCode.INVALID_ARGUMENT
    assert server_status_of(NotFound("no session 'x'")) == (grpc.StatusCode.NOT_FOUND, "no session 'x'")


def test_render_refuses_weights_evaluate_would_refuse(client):
    session = client.create_session(**SMALL_SESSION).session_id
    for bad in (0.0, -1.0, float("nan")):
        weights = {**TRUE_PROXY, "speed": bad}
        code, message = status_of(lambda w=weights: client.render("env-0", {"bad": w}, session_id=session))
        assert code == grpc.StatusCode.INVALID_ARGUMENT and "positive and finite" in message


def test_requests_are_validated_before_any_planning(client):
    session = client.create_session(**SMALL_SESSION).session_id
    client.update_belief(session, TRUE_PROXY, ["env-0"])
    missing = {k: v for k, v in TRUE_PROXY.items() if k != "speed"}
    started = time.perf_counter()
    code, message = status_of(lambda: client.evaluate(session, {"w": missing}, num_deploy_tasks=500))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "missing weight" in message
    code, message = status_of(lambda: client.update_belief(session, TRUE_PROXY, ["env-1"], add_feature="dist_cars"))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "already active" in message
    # Planning 500 deploy tasks or 60 normalisers takes seconds; refusing them takes none of it.
    assert time.perf_counter() - started < 5.0
    request = pb.EvaluateRequest(
        session_id=session,
        weights=[pb.Weights(label="w", weights=TRUE_PROXY)],
        environments=[pb.Environment(task=[0.0] * 6)] * 600,
    )
    code, message = status_of(lambda: client.stub.Evaluate(request))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "500" in message


def test_proposals_without_a_posterior_are_as_documented(client):
    session = client.create_session(**SMALL_SESSION).session_id
    for acquisition in ("max_info", "violations"):
        code, message = status_of(lambda a=acquisition: client.propose_environment(session, acquisition=a))
        assert code == grpc.StatusCode.FAILED_PRECONDITION and "UpdateBelief" in message
    for acquisition in ("random", "difficult"):  # these need no posterior (proto and README say so)
        assert len(client.propose_environment(session, acquisition=acquisition).proposals) == 1


def test_a_cancelled_proposal_leaves_no_unretrieved_task_exception(client, server):
    session = client.create_session(**SMALL_SESSION).session_id
    client.update_belief(session, TRUE_PROXY, ["env-0"])
    stream = client.propose_environment_stream(session, num_candidates=256)
    next(iter(stream))
    stream.cancel()
    time.sleep(3)  # the planner notices at its next chunk
    client.get_session(session)  # the server still answers
    assert "never retrieved" not in server.log()


def test_concurrent_updates_report_their_own_compute_time(client):
    from concurrent.futures import ThreadPoolExecutor

    small = client.create_session(**SMALL_SESSION).session_id
    large = client.create_session(**{**SMALL_SESSION, "num_normalisers": 2000}).session_id

    def timed(session):
        started = time.perf_counter()
        env = pb.EnvironmentRef(environment_id="env-1")
        _, call = client.stub.UpdateBelief.with_call(
            pb.UpdateBeliefRequest(session_id=session, proxy=TRUE_PROXY, environments=[env])
        )
        wall = time.perf_counter() - started
        compute = float(dict(call.trailing_metadata())["ard-compute-ms"]) / 1000
        return wall, compute

    with ThreadPoolExecutor(2) as pool:
        results = list(pool.map(timed, [large, small]))
    for wall, compute in results:
        assert 0 < compute <= wall


def test_sessions_are_listed_a_page_at_a_time(client):
    created = [client.create_session(**SMALL_SESSION).session_id for _ in range(3)]
    first = client.stub.ListSessions(pb.ListSessionsRequest(page_size=2))
    assert len(first.sessions) == 2 and first.next_page_token
    everything = client.list_sessions(page_size=2)
    ids = [s.session_id for s in everything]
    assert len(ids) == len(set(ids)) and set(created) <= set(ids)
    assert all(s.create_time.seconds > 1_700_000_000 for s in everything)  # a Timestamp
    code, _ = status_of(lambda: client.stub.ListSessions(pb.ListSessionsRequest(page_token="bogus")))
    assert code == grpc.StatusCode.INVALID_ARGUMENT


def test_invalid_arguments_name_their_fields(client):
    from ard_pp_service.client import field_violations

    with pytest.raises(grpc.RpcError) as error:
        client.create_session(**{**SMALL_SESSION, "beta": -1.0})
    assert error.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert [field for field, _ in field_violations(error.value)] == ["config.beta"]
    with pytest.raises(grpc.RpcError) as error:
        client.get_session("x" * 500)
    assert field_violations(error.value)[0][0] == "session_id"
    with pytest.raises(grpc.RpcError) as error:
        client.get_session("nope")
    assert field_violations(error.value) == []  # NOT_FOUND carries none
