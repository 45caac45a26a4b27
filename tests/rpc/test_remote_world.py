"""Remote worlds: the ard server planning through a WorldService in another process.

Real processes throughout: `ard serve`, `ard world serve --world lavaland` (a Python world), the
JavaScript Lavaland (clients/node/lavaland_world.js) and, for the fault tests, a Lavaland world that
misbehaves on purpose (faulty_world.py). Clients talk to `ard serve` over real channels. The
contract's finer points (float32, restarts) use a tiny world served in this process (precise_world.py).
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import sys
import threading
import time

import grpc
import numpy as np
import pytest

from ard_pp.env.lavaland import LavalandWorld
from ard_pp_service.launcher import start_process, start_server, start_world_server

from .server_helpers import ROOT
from .server_helpers import SMALL as SERVICE_SMALL

TRUE = {"target": 1.0, "dirt": 0.1, "grass": 0.4, "lava": 4.0}
LAVA_BLIND = {**TRUE, "lava": 0.01}
# The sizes of every other service test's sessions (test_lavaland_service's Lavaland loop among them),
# so the servers and worlds of one run compile each program once (the run's compilation cache).
SMALL = {**SERVICE_SMALL, "seed": 11}


def status_of(call):
    with pytest.raises(grpc.RpcError) as error:
        call()
    return error.value.code(), error.value.details()


# How long the service may take to reach a world that (re)started on an endpoint it saw fail: its
# channel waits up to 1 s between connection attempts (remote_connection), longer on a loaded machine.
RECONNECT_S = 15.0


def once_reachable(call):
    """`call()`, repeated while the service answers UNAVAILABLE (the documented retryable code) for
    up to RECONNECT_S seconds; returns its result or raises its last error."""
    deadline = time.monotonic() + RECONNECT_S
    while True:
        try:
            return call()
        except grpc.RpcError as error:
            if error.code() != grpc.StatusCode.UNAVAILABLE or time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def status_once_reachable(call):
    """`status_of(call)`, once the service reaches the world (see `once_reachable`)."""
    with pytest.raises(grpc.RpcError) as error:
        once_reachable(call)
    return error.value.code(), error.value.details()


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def start_faulty_world(fault: str, *extra: str, port: int = 0):
    from ard_pp_service.launcher import RunningServer

    args = [sys.executable, os.path.join(ROOT, "tests", "rpc", "faulty_world.py"), "--fault", fault]
    args += ["--port", str(port), *extra]
    process, address, output = start_process(args, what="faulty world")
    return RunningServer(process, address, "", args, output)


def start_js_world():
    from ard_pp_service.launcher import RunningServer

    if shutil.which("node") is None:
        pytest.fail("the JavaScript world needs Node.js (make test installs its packages)")
    args = ["node", os.path.join(ROOT, "clients", "node", "lavaland_world.js"), "--port", "0"]
    process, address, output = start_process(args, what="JavaScript Lavaland world")
    return RunningServer(process, address, "", args, output)


@pytest.fixture(scope="module")
def worlds():
    """The Python world, the JavaScript world, and an ard server that may dial both (and a dead port)."""
    python_world, js_world = start_world_server("lavaland"), start_js_world()
    yield python_world, js_world
    python_world.stop()
    js_world.stop()


@pytest.fixture(scope="module")
def ard(worlds, tmp_path_factory):
    python_world, js_world = worlds
    # Both spellings of the flag: HOST:PORT and grpc://HOST:PORT (the JavaScript world's sessions match it).
    allowed = ["--allow-world-endpoint", python_world.address, "--allow-world-endpoint", f"grpc://{js_world.address}"]
    running = start_server(str(tmp_path_factory.mktemp("remote") / "ard.sqlite"), *allowed)
    yield running
    running.stop()


@pytest.fixture()
def client(ard):
    from ard_pp_service.client import ArdClient

    with ArdClient(ard.address) as connection:
        yield connection


def tasks_of(proposals) -> np.ndarray:
    return np.array([list(p.environment.task) for p in proposals], np.float32)


def test_a_design_loop_through_the_python_world(client, worlds):
    python_world, _ = worlds
    created = client.create_session(**{**SMALL, "world": f"grpc://{python_world.address}", "mode": "joint"})
    assert created.config.world == f"grpc://{python_world.address}"
    assert list(created.features) == list(TRUE)  # the world's own defaults, from DescribeWorld
    assert [e.environment_id for e in created.environments] == ["env-0", "env-1"]  # its initial set
    sid = created.session_id
    first = client.update_belief(sid, LAVA_BLIND, ["env-0", "env-1"])
    assert first.version == 1 and np.isfinite(first.evidence_increment)
    for acquisition in ("max_info", "random", "difficult", "violations"):
        result = client.propose_environment(sid, acquisition=acquisition, top_k=2)
        assert len(result.proposals) == 2, acquisition
        LavalandWorld().check_tasks(tasks_of(result.proposals))
    best = client.propose_environment(sid).proposals[0]
    second = client.update_belief(sid, TRUE, [best.environment_id], request_id="loop-2")
    assert second.version == 2
    evaluation = client.evaluate(sid, {"w*": TRUE}, num_posterior_samples=4, num_deploy_tasks=20)
    regret = {e.label: e.mean_regret for e in evaluation.evaluations}
    assert regret["w*"] == 0.0 and set(regret) == {"w*", "posterior"}
    png = client.render(best.environment_id, {"w*": TRUE}, session_id=sid)
    assert png[:4] == b"\x89PNG"
    # Feature augmentation: old proxies are re-scored from the world's all-feature sums.
    third = client.update_belief(sid, {**TRUE, "near_lava": 0.5}, [best.environment_id], add_feature="near_lava")
    assert [f.feature for f in third.summary.features] == [*TRUE, "near_lava"]


def test_the_javascript_world_gives_the_in_process_session_bit_for_bit(client, worlds):
    """Same seed, same proxies: posterior summaries and proposals equal to the last bit.

    Compared exactly: every FeatureSummary field (mean, sd, interval, ess, rhat NaN-ness, E[w]),
    the evidence increment, and each proposal's environment, score and standard error. Lavaland's
    feature counts are integers and the JavaScript planner rounds every step to float32 as XLA
    does, so nothing is left to tolerance.
    """
    _, js_world = worlds

    def run(world: str):
        created = client.create_session(**{**SMALL, "world": world})
        sid = created.session_id
        rows = [client.update_belief(sid, LAVA_BLIND, ["env-0"])]
        proposals = [client.propose_environment(sid, top_k=3)]
        rows.append(client.update_belief(sid, TRUE, [proposals[0].proposals[0].environment_id]))
        proposals.append(client.propose_environment(sid, top_k=3))
        proposals.append(client.propose_environment(sid, acquisition="random", top_k=3))
        return rows, proposals

    local_rows, local_proposals = run("lavaland")
    remote_rows, remote_proposals = run(f"grpc://{js_world.address}")
    for local, remote in zip(local_rows, remote_rows):
        assert local.evidence_increment == remote.evidence_increment
        for a, b in zip(local.summary.features, remote.summary.features, strict=True):
            fields = ("feature", "mean", "sd", "interval_low", "interval_high", "ess", "weight_mean")
            assert [getattr(a, f) for f in fields] == [getattr(b, f) for f in fields]
            assert np.isnan(a.rhat) == np.isnan(b.rhat)
    for local, remote in zip(local_proposals, remote_proposals):
        assert np.array_equal(tasks_of(local.proposals), tasks_of(remote.proposals))
        assert [p.score for p in local.proposals] == [p.score for p in remote.proposals]
        assert [p.standard_error for p in local.proposals] == [p.standard_error for p in remote.proposals]


def test_a_session_cannot_name_an_endpoint_that_is_not_allowed(client):
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    listener.settimeout(1.0)
    port = listener.getsockname()[1]
    try:
        code, message = status_of(lambda: client.create_session(**{**SMALL, "world": f"grpc://127.0.0.1:{port}"}))
        assert code == grpc.StatusCode.PERMISSION_DENIED
        assert f"127.0.0.1:{port}" in message and "--allow-world-endpoint" in message
        with pytest.raises(TimeoutError):
            listener.accept()  # nothing was dialled
    finally:
        listener.close()
    code, message = status_of(lambda: client.create_session(world="grpc://no-port"))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "grpc://HOST:PORT" in message


@pytest.fixture(scope="module")
def fault_server(tmp_path_factory):
    """An ard server allowed to dial three ports, where the tests start (and kill) worlds; it retries
    an unavailable world twice, 0.1 s apart (the defaults: 4 times over 3 s)."""
    ports = [free_port() for _ in range(3)]
    allowed = [arg for port in ports for arg in ("--allow-world-endpoint", f"127.0.0.1:{port}")]
    policy = ["--world-retries", "2", "--world-retry-backoff", "0.1"]
    running = start_server(str(tmp_path_factory.mktemp("faults") / "ard.sqlite"), *allowed, *policy)
    yield running, ports
    running.stop()


def test_a_world_killed_mid_update_leaves_the_session_as_it_was(fault_server, tmp_path):
    from ard_pp_service.client import ArdClient

    ard, (port, _, _) = fault_server
    log = tmp_path / "plan.log"
    world = start_faulty_world("slow", "--delay", "2", "--log", str(log), port=port)
    with ArdClient(ard.address) as client:
        sid = client.create_session(**{**SMALL, "world": f"grpc://127.0.0.1:{port}"}).session_id
        outcome = {}

        def update():
            try:
                outcome["reply"] = client.update_belief(sid, LAVA_BLIND, ["env-0"], request_id="first")
            except grpc.RpcError as error:
                outcome["error"] = error

        thread = threading.Thread(target=update)
        thread.start()
        deadline = time.time() + 60
        while not (log.exists() and "start" in log.read_text()) and time.time() < deadline:
            time.sleep(0.05)
        world.kill()  # in the middle of a Plan call
        thread.join(timeout=60)
        error = outcome["error"]
        assert error.code() == grpc.StatusCode.UNAVAILABLE
        assert f"127.0.0.1:{port}" in error.details()
        # --world-retries 2: each Plan request was tried twice more, never a third time.
        retried = re.findall(rf"127\.0\.0\.1:{port} unavailable, retrying Plan \((\d+)\)", ard.log())
        assert retried and max(map(int, retried)) == 2, ard.log()[-3000:]
        assert client.get_session(sid).version == 0
        code, _ = status_of(lambda: client.get_posterior(sid))
        assert code == grpc.StatusCode.FAILED_PRECONDITION  # nothing was stored

        revived = start_world_server("lavaland", port=port)
        try:
            reply = once_reachable(lambda: client.update_belief(sid, LAVA_BLIND, ["env-0"], request_id="first"))
            assert reply.version == 1
            again = client.update_belief(sid, LAVA_BLIND, ["env-0"], request_id="first")
            assert again.SerializeToString() == reply.SerializeToString()  # applied once
        finally:
            revived.stop()

        # Another world on the same endpoint: described again after the lost connection, and refused.
        impostor = start_faulty_world("renamed", port=port)
        try:
            code, message = status_once_reachable(lambda: client.update_belief(sid, TRUE, ["env-1"]))
            assert code == grpc.StatusCode.FAILED_PRECONDITION
            assert "different world" in message and "name" in message and f"127.0.0.1:{port}" in message
            assert client.get_session(sid).version == 1
        finally:
            impostor.stop()


def test_a_world_answering_wrong_replies_is_a_failed_precondition(fault_server):
    from concurrent.futures import ThreadPoolExecutor

    from ard_pp_service.client import ArdClient

    ard, ports = fault_server
    faults = {"nan": "non-finite", "shape": "feature sums", "names": "not_a_feature"}
    with ThreadPoolExecutor(len(faults)) as pool:  # the three worlds start side by side
        worlds = list(pool.map(lambda args: start_faulty_world(args[0], port=args[1]), zip(faults, ports)))
    try:
        with ArdClient(ard.address) as client:
            for (fault, problem), port in zip(faults.items(), ports):
                sid = client.create_session(**{**SMALL, "world": f"grpc://127.0.0.1:{port}"}).session_id
                code, message = status_once_reachable(lambda sid=sid: client.update_belief(sid, LAVA_BLIND, ["env-0"]))
                assert code == grpc.StatusCode.FAILED_PRECONDITION, fault
                assert problem in message and f"127.0.0.1:{port}" in message, (fault, message)
                assert client.get_session(sid).version == 0
    finally:
        for world in worlds:
            world.stop()


def test_a_world_slower_than_the_deadline_is_no_longer_asked(fault_server, tmp_path):
    from ard_pp_service.client import ArdClient

    ard, (_, port, _) = fault_server
    log = tmp_path / "plan.log"
    world = start_faulty_world("slow", "--delay", "3", "--log", str(log), port=port)
    try:
        with ArdClient(ard.address) as client:
            sid = client.create_session(**{**SMALL, "world": f"grpc://127.0.0.1:{port}"}).session_id
            code, _ = status_of(lambda: client.update_belief(sid, LAVA_BLIND, ["env-0"], timeout=1.5))
            assert code == grpc.StatusCode.DEADLINE_EXCEEDED
            time.sleep(3)  # any further request would have followed the deadline at once
            starts = log.read_text().count("start")
            assert 1 <= starts <= 2  # the requests in flight at the deadline (max_in_flight), no more
            time.sleep(1)
            assert log.read_text().count("start") == starts
            assert client.get_session(sid).version == 0
    finally:
        world.stop()


def test_a_world_that_comes_up_during_the_retries_answers_and_one_that_never_does_is_unavailable(caplog):
    """Unary calls and Plan share one retry loop: UNAVAILABLE is retried with backoff (logged), then
    raised as WorldUnavailable, a retryable WorldError. The world here is served in this process,
    started 0.5 s late."""
    from ard_pp.env import make_world
    from ard_pp.errors import WorldError
    from ard_pp_service.ard.v1 import world_pb2 as wpb
    from ard_pp_service.remote_world import WorldCallPolicy, WorldConnection, WorldUnavailable
    from ard_pp_service.world_server import WorldServicer, build_world_server

    assert WorldCallPolicy().retry_window_s == pytest.approx(3.0)  # the defaults docs/remote-worlds.md gives
    port = free_port()
    server, _ = build_world_server(WorldServicer(make_world("lavaland")), "127.0.0.1", port)
    late_start = threading.Timer(0.5, server.start)
    late_start.start()
    connection = WorldConnection(f"127.0.0.1:{port}", policy=WorldCallPolicy(retries=6))
    try:
        with caplog.at_level("WARNING", logger="ard_pp_service.remote_calls"):
            reply = connection.call("DescribeWorld", wpb.DescribeWorldRequest(), limit=5.0)
        assert reply.name == "lavaland"
        assert any("retrying DescribeWorld" in record.getMessage() for record in caplog.records)
    finally:
        late_start.join()
        connection.close()
        server.stop(None)

    nobody = WorldConnection(f"127.0.0.1:{free_port()}", policy=WorldCallPolicy(retries=1))
    try:
        with pytest.raises(WorldUnavailable, match="unavailable \\(DescribeWorld\\)") as raised:
            nobody.call("DescribeWorld", wpb.DescribeWorldRequest(), limit=2.0)
        assert isinstance(raised.value, WorldError) and raised.value.retryable
    finally:
        nobody.close()


def test_the_allow_world_endpoint_flag_takes_both_spellings_and_refuses_others_with_status_2(capsys):
    from ard_pp_service.app import settings_from_args
    from ard_pp_service.remote_world import WorldCallPolicy

    settings = settings_from_args(["--allow-world-endpoint", "grpc://127.0.0.1:5", "--allow-world-endpoint", "h:6"])
    assert settings.allowed_world_endpoints == ["127.0.0.1:5", "h:6"]
    assert settings.world_calls == WorldCallPolicy()
    for bad in ("grpc://127.0.0.1", "http://h:5", "h:0", "grpc://h:5/path", "h:port"):
        with pytest.raises(SystemExit) as exit_:
            settings_from_args(["--allow-world-endpoint", bad])
        assert exit_.value.code == 2, bad
        assert "HOST:PORT or grpc://HOST:PORT" in capsys.readouterr().err
    flags = ["--world-retries", "1", "--world-retry-backoff", "0.5", "--world-retry-max-backoff", "1"]
    flags += ["--world-call-timeout", "3", "--world-plan-timeout", "40", "--world-render-timeout", "5"]
    assert settings_from_args(flags).world_calls == WorldCallPolicy(1, 0.5, 1.0, 3.0, 40.0, 5.0)
    with pytest.raises(SystemExit) as exit_:
        settings_from_args(["--world-plan-timeout", "0"])
    assert exit_.value.code == 2 and "plan_timeout_s" in capsys.readouterr().err


def test_both_worlds_plan_with_zero_weights_and_refuse_negative_or_non_finite_ones(worlds):
    """The service names every feature of the world and sends 0 for those a session does not use."""
    from ard_pp_service.ard.v1 import world_pb2 as wpb
    from ard_pp_service.ard.v1 import world_pb2_grpc

    features = [*TRUE, "near_lava"]
    environments = wpb.PlanEnvironments(
        indices=wpb.EnvironmentIndices(environment_set=wpb.ENVIRONMENT_SET_INITIAL, indices=[0])
    )
    for world in worlds:
        with grpc.insecure_channel(world.address) as channel:
            stub = world_pb2_grpc.WorldServiceStub(channel)

            def plan(weights, stub=stub):
                request = wpb.PlanRequest(
                    features=features, weights=weights, environments=environments, layout=wpb.PLAN_LAYOUT_PAIRS
                )
                return list(stub.Plan(request, timeout=30))

            blocks = plan([*TRUE.values(), 0.0])
            assert blocks[0].num_rows == 1 and list(blocks[0].features) == features
            zero_lava = plan([1.0, 0.1, 0.4, 0.0, 0.0])[0]
            assert len(zero_lava.feature_sums) == 5
            for bad in (-0.5, float("nan"), float("inf")):
                code, message = status_of(lambda bad=bad: plan([1.0, 0.1, 0.4, bad, 0.0]))
                assert code == grpc.StatusCode.INVALID_ARGUMENT, (world.args, bad)
                assert "finite and non-negative" in message and "lava" in message


def test_both_worlds_answer_get_environments_with_limit_zero_in_their_own_page_size(worlds):
    from ard_pp_service.ard.v1 import world_pb2 as wpb
    from ard_pp_service.ard.v1 import world_pb2_grpc

    candidates = LavalandWorld().devel_tasks()
    for world in worlds:
        with grpc.insecure_channel(world.address) as channel:
            stub = world_pb2_grpc.WorldServiceStub(channel)
            get = stub.GetEnvironments
            page = get(wpb.GetEnvironmentsRequest(environment_set=wpb.ENVIRONMENT_SET_CANDIDATE, offset=3), timeout=30)
            assert page.offset == 3 and page.count >= 1
            values = np.asarray(page.values).reshape(page.count, -1)
            assert np.array_equal(values, candidates[3 : 3 + page.count])
            end = get(wpb.GetEnvironmentsRequest(environment_set=wpb.ENVIRONMENT_SET_INITIAL, offset=2), timeout=30)
            assert end.count == 0 and not end.values
            code, _ = status_of(lambda get=get: get(wpb.GetEnvironmentsRequest(offset=0), timeout=30))
            assert code == grpc.StatusCode.INVALID_ARGUMENT  # ENVIRONMENT_SET_UNSPECIFIED


def test_render_on_a_world_that_cannot_draw_is_failed_precondition_and_the_world_is_not_asked(client, worlds):
    _, js_world = worlds  # can_render = false (it would answer UNIMPLEMENTED)
    sid = client.create_session(**{**SMALL, "world": f"grpc://{js_world.address}"}).session_id
    code, message = status_of(lambda: client.render("env-0", {"w*": TRUE}, session_id=sid))
    assert code == grpc.StatusCode.FAILED_PRECONDITION
    assert "cannot draw environments" in message and "UNIMPLEMENTED" not in message


def test_environments_that_float32_cannot_hold_travel_back_by_index_and_unused_features_get_weight_0():
    """The service keeps environments as float32 but the world plans its own doubles: members of a
    set go back by index (members equal in float32 as the first of them), other environments as
    their float32 values; the weights name every feature, 0 where the session does not use it."""
    from ard_pp_service.ard.v1 import world_pb2 as wpb
    from ard_pp_service.remote_world import RemoteWorld

    from .precise_world import CANDIDATES, INITIAL, TINY, PreciseWorld, serve

    servicer, port = PreciseWorld(), free_port()
    server = serve(servicer, port)
    world = RemoteWorld.connect(f"127.0.0.1:{port}", features=("f1",))
    try:
        assert np.array_equal(world.initial_tasks(), INITIAL.astype(np.float32))
        assert world.initial_tasks()[0, 0] == np.float32(0.1) and TINY != 0.1
        _, _, sums, _ = world.plan_batch(None, np.array([[2.0]]), world.initial_tasks()[:1])
        sent = servicer.planned[-1]
        assert sent["how"] == ("indices", wpb.ENVIRONMENT_SET_INITIAL, [0])
        assert sent["tasks"][0, 0] == TINY  # the world's own double, not its float32 rounding
        assert sent["features"] == ["f0", "f1", "f2"]
        assert sent["weights"].tolist() == [[0.0, 2.0, 0.0]]
        assert sums.tolist() == [[2.0]]  # f1 = w1 * y

        candidates = world.devel_tasks()
        assert np.array_equal(candidates[0], candidates[1])  # 0.1 and 0.1 + 1e-9 are one float32
        world.plan_product(None, np.array([[1.0], [3.0]]), candidates[1:])
        assert servicer.planned[-1]["how"] == ("indices", wpb.ENVIRONMENT_SET_CANDIDATE, [0, 2])
        assert servicer.planned[-1]["tasks"][0, 0] == CANDIDATES[0, 0]

        own = np.array([[0.2, 0.7]], np.float32)  # in no set: by value, float32 widened to double
        world.plan_batch(None, np.array([[1.0]]), own)
        sent = servicer.planned[-1]
        assert sent["how"] == ("values",)
        assert sent["tasks"].tolist() == own.astype(np.float64).tolist()
        assert sent["tasks"][0, 0] == 0.20000000298023224
    finally:
        world.connection.close()
        server.stop(None)


def test_a_restarted_world_is_described_again_and_refused_if_its_description_or_sets_changed():
    from ard_pp.errors import WorldError
    from ard_pp_service.remote_world import RemoteWorld, WorldReplyError

    from .precise_world import INITIAL, PreciseWorld, serve

    port = free_port()
    first = PreciseWorld()
    server = serve(first, port)
    world = RemoteWorld.connect(f"127.0.0.1:{port}", features=("f0", "f1"))
    try:
        tasks = world.initial_tasks()
        world.plan_batch(None, np.ones((2, 2)), tasks)
        assert first.calls == ["DescribeWorld", "GetEnvironments", "Plan"]
        assert not world.connection.needs_check

        def restart(servicer: PreciseWorld):
            nonlocal server
            before = world.connection.generation
            server.stop(None).wait()
            # The channel notices the lost connection in a few milliseconds; a world process takes
            # far longer to come back, but this one is back at once, so wait for the notice. (Not
            # for `needs_check`: after a refused world it is already true, and a notice arriving
            # after the next check would make the call after it check once more.)
            deadline = time.monotonic() + 10
            while world.connection.generation == before and time.monotonic() < deadline:
                time.sleep(0.01)
            assert world.connection.needs_check
            server = serve(servicer, port)
            return servicer

        same = restart(PreciseWorld())
        world.plan_batch(None, np.ones((2, 2)), tasks)  # the same world again: described, sets compared
        assert same.calls == ["DescribeWorld", "GetEnvironments", "Plan"]

        renamed = restart(PreciseWorld(name="other"))
        with pytest.raises(WorldReplyError, match="different world.*changed: name") as raised:
            world.plan_batch(None, np.ones((2, 2)), tasks)
        assert isinstance(raised.value, WorldError) and not raised.value.retryable
        assert "Plan" not in renamed.calls  # refused before anything was planned

        reordered = restart(PreciseWorld(initial=INITIAL[::-1].copy()))  # index 0 is another map now
        for _ in range(2):  # refused on every call, not once
            with pytest.raises(WorldReplyError, match="different initial set"):
                world.plan_batch(None, np.ones((2, 2)), tasks)
        assert "Plan" not in reordered.calls

        back = restart(PreciseWorld())
        world.plan_batch(None, np.ones((2, 2)), tasks)
        assert back.calls == ["DescribeWorld", "GetEnvironments", "Plan"]
    finally:
        world.connection.close()
        server.stop(None)
