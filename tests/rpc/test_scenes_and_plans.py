"""The studio's calls through the real server: ListWorlds, GetScene, PlanTrajectories (positions,
features equal to the library's plans, posterior draws and their spreads, refusals with field
paths), Session.updates, plans answered while a long proposal runs on another session, and the
background threads' lower priority."""

import math
import os
import statistics
import subprocess
import sys
import threading
import time

import grpc
import numpy as np
import pytest

from ard_pp.env import installed_worlds, make_world
from ard_pp.env.highway import FEATURES, TRUE_WEIGHTS
from ard_pp.plan import plan_trajectories
from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.ard.v1 import scene_pb2 as spb
from ard_pp_service.client import ArdClient, field_violations

from .server_helpers import SMALL

LAVA_TRUE = {"target": 1.0, "dirt": 0.1, "grass": 0.4, "lava": 4.0}
LAVA_BLIND = {**LAVA_TRUE, "lava": 0.01}
ROAD_TRUE = dict(zip(FEATURES, TRUE_WEIGHTS.tolist()))


def refusal(call):
    with pytest.raises(grpc.RpcError) as raised:
        call()
    return raised.value


@pytest.fixture(scope="module")
def lavaland(server):
    with ArdClient(server.address) as client:
        yield client, client.create_session(**{**SMALL, "world": "lavaland"})


@pytest.fixture(scope="module")
def road(server):
    with ArdClient(server.address) as client:
        yield client, client.create_session(**{**SMALL, "world": "highway", "planner": "quick"})


def test_list_worlds_describes_every_installed_world(client):
    worlds = {w.name: w for w in client.list_worlds()}
    assert list(worlds) == list(installed_worlds())
    grid = worlds["lavaland"]
    assert list(grid.features) == list(LAVA_TRUE) and list(grid.extra_features) == ["near_lava"]
    assert list(grid.violation_names) == ["lava", "missed_target"] and list(grid.planners) == ["exact"]
    assert (grid.task_dim, len(grid.task_fields), grid.task_fields[-1], grid.horizon) == (102, 102, "start_col", 20)
    assert grid.has_true_reward and grid.has_scene and grid.can_render and grid.has_difficulty
    highway = worlds["highway"]
    world = make_world("highway")
    assert list(highway.planners)[0] == world.default_planner.name  # the default first
    assert sorted(highway.planners) == sorted(world.planner_presets)
    assert (highway.horizon, highway.task_dim, list(highway.features)) == (10, 6, list(FEATURES))
    assert worlds["highway-bounded"].has_scene


def test_get_scene_of_a_lavaland_map_by_id_and_by_value(lavaland):
    client, session = lavaland
    task = list(session.environments[1].environment.task)
    scene = client.get_scene(session.session_id, "env-1")
    assert scene == client.get_scene(session.session_id, task)
    assert (scene.view.width, scene.view.height, scene.horizon) == (10, 10, 20)
    cells = [s for s in scene.shapes if s.kind == spb.SHAPE_KIND_RECT]
    assert len(cells) == 100
    terrains = ("dirt", "grass", "lava", "target")
    assert [c.label for c in cells] == [terrains[int(code)] for code in task[:100]]
    (start,) = [s for s in scene.shapes if s.label == "start"]
    assert list(start.points) == [task[101] + 0.5, task[100] + 0.5]


def test_get_scene_of_a_highway_environment_has_moving_cars(road):
    client, session = road
    task = list(session.environments[0].environment.task)
    scene = client.get_scene(session.session_id, "env-0")
    assert (scene.horizon, scene.time_step) == (10, 0.25)
    cars = [s for s in scene.shapes if s.label.startswith("car ")]
    assert len(cars) == 2 and all(len(car.track) == 22 for car in cars)
    for car, start_y in zip(cars, task[:2]):
        assert math.isclose(np.mean(car.points[0::2]), start_y, abs_tol=1e-6)  # scene x = the world's y
        assert math.isclose(car.track[-2], 0.5 * 0.25 * 10)  # constant speed over the horizon
    assert len([s for s in scene.shapes if s.label.startswith("cone")]) == 2
    assert any(s.kind == spb.SHAPE_KIND_TEXT and s.text == "goal lane" for s in scene.shapes)
    assert all(s.dash for s in scene.shapes if s.label == "lane line")


def test_plan_trajectories_gives_the_library_plans_with_positions(lavaland):
    client, session = lavaland
    world = make_world("lavaland")
    task = np.array(session.environments[0].environment.task, np.float32)
    weights = {"true": LAVA_TRUE, "blind": LAVA_BLIND}
    reply = client.plan_trajectories(session.session_id, "env-0", weights)
    vectors = np.array([[w[f] for f in world.features] for w in weights.values()], np.float32)
    expected = plan_trajectories(vectors, np.tile(task, (2, 1)), None, world)
    assert [t.label for t in reply.trajectories] == ["true", "blind"]
    for i, trajectory in enumerate(reply.trajectories):
        assert [trajectory.features[f] for f in world.features] == expected.features[i].tolist()  # bit for bit
        assert {k: trajectory.violations[k] for k in world.violation_names} == {
            k: float(v[i]) for k, v in expected.violations.items()
        }
        positions = np.array(trajectory.positions).reshape(world.horizon + 1, 2)
        np.testing.assert_array_equal(positions, expected.states[i][:, ::-1] + 0.5)  # cell centres, (x, y)
        assert trajectory.reward == pytest.approx(float(vectors[i] @ expected.features[i]))
    assert reply.compute_ms > 0 and not reply.spreads


def test_plan_trajectories_on_the_highway_matches_the_library_bit_for_bit(road, fast_planner):
    client, session = road
    world = make_world("highway")
    task = np.array(session.environments[1].environment.task, np.float32)
    reply = client.plan_trajectories(session.session_id, task.tolist(), {"true": ROAD_TRUE})
    expected = plan_trajectories(TRUE_WEIGHTS[None], task[None], fast_planner, world)
    (trajectory,) = reply.trajectories
    assert [trajectory.features[f] for f in FEATURES] == expected.features[0].tolist()
    positions = np.array(trajectory.positions).reshape(11, 2)
    np.testing.assert_array_equal(positions, expected.states[0][:, [1, 0]].astype(np.float64))


def test_posterior_draws_are_planned_with_their_spreads_and_updates_are_listed(server):
    world = make_world("lavaland")
    with ArdClient(server.address) as client:
        session = client.create_session(**{**SMALL, "world": "lavaland", "mode": "joint"})
        sid = session.session_id
        assert not session.updates
        refused = refusal(lambda: client.plan_trajectories(sid, "env-0", num_posterior_samples=4))
        assert refused.code() == grpc.StatusCode.FAILED_PRECONDITION and "no posterior" in refused.details()
        client.update_belief(sid, LAVA_BLIND, ["env-0"])
        reply = client.plan_trajectories(sid, "env-1", {"proxy": LAVA_BLIND}, num_posterior_samples=8)
        assert reply.version == 1
        assert [t.label for t in reply.trajectories] == ["proxy"] + [f"posterior {i}" for i in range(8)]
        particles = np.exp(np.array(client.get_posterior(sid).log_weights).reshape(-1, 4))
        draws = reply.trajectories[1:]
        vectors = np.array([[d.weights[f] for f in LAVA_TRUE] for d in draws], np.float32)
        for vector in vectors:
            assert np.isclose(particles, vector, rtol=1e-6).all(axis=1).any()  # a posterior particle
        task = np.array(session.environments[1].environment.task, np.float32)
        expected = plan_trajectories(vectors, np.tile(task, (8, 1)), None, world)
        sums = np.array([[d.features[f] for f in LAVA_TRUE] for d in draws])
        np.testing.assert_array_equal(sums, expected.features)
        assert [s.feature for s in reply.spreads] == list(LAVA_TRUE)
        for spread, column in zip(reply.spreads, sums.T):
            assert spread.mean == pytest.approx(column.mean()) and spread.sd == pytest.approx(column.std())
            scale = abs(column.mean()) + column.std()
            assert spread.relative_spread == pytest.approx(column.std() / scale if scale else 0.0)
        # The default draws are Evaluate's, fixed by the version; a seed picks others, reproducibly.
        again = client.plan_trajectories(sid, "env-1", num_posterior_samples=8)
        assert [t.weights for t in again.trajectories] == [t.weights for t in draws]
        seeded = [client.plan_trajectories(sid, "env-1", num_posterior_samples=8, seed=5) for _ in range(2)]
        assert [t.weights for t in seeded[0].trajectories] == [t.weights for t in seeded[1].trajectories]
        assert [t.weights for t in seeded[0].trajectories] != [t.weights for t in draws]

        client.update_belief(sid, {**LAVA_TRUE, "near_lava": 0.5}, ["env-1"], add_feature="near_lava")
        updates = client.get_session(sid).updates
        assert [u.version for u in updates] == [1, 2]
        assert dict(updates[0].proxy) == LAVA_BLIND and list(updates[0].environment_ids) == ["env-0"]
        assert list(updates[1].environment_ids) == ["env-0", "env-1"]  # joint: every environment so far
        assert (updates[0].add_feature, updates[1].add_feature) == ("", "near_lava")
        listed = {s.session_id: s for s in client.list_sessions()}[sid]
        assert list(listed.updates) == list(updates)
        # Plans after add_feature are over the five features.
        planned = client.plan_trajectories(sid, "env-1", {"w": {**LAVA_TRUE, "near_lava": 1.0}}).trajectories[0]
        assert sorted(planned.features) == sorted([*LAVA_TRUE, "near_lava"])


def with_weights(values, label="w"):
    return pb.Weights(weights=values, label=label)


def plan_request(sid, **fields):
    fields.setdefault("environment", pb.EnvironmentRef(environment_id="env-0"))
    fields.setdefault("weights", [with_weights(LAVA_TRUE)])
    return pb.PlanTrajectoriesRequest(session_id=sid, **fields)


PLAN_CASES = [
    ("65 weight sets", {"weights": [with_weights(LAVA_TRUE)] * 65}, "weights", "at most 64 weight sets"),
    ("65 draws", {"num_posterior_samples": 65}, "num_posterior_samples", "less than or equal to 64"),
    ("negative draws", {"num_posterior_samples": -1}, "num_posterior_samples", "greater than or equal to 0"),
    ("nothing to plan", {"weights": []}, "weights", "nothing to plan"),
    ("no environment", {"environment": None}, "environment", "an environment is required"),
    (
        "unknown environment id",
        {"environment": pb.EnvironmentRef(environment_id="env-99")},
        "environment.environment_id",
        "unknown environment id 'env-99'",
    ),
    (
        "short environment",
        {"environment": pb.EnvironmentRef(environment=pb.Environment(task=[0.0] * 6))},
        "environment.environment.task",
        "102 finite numbers",
    ),
    (
        "non-finite environment",
        {"environment": pb.EnvironmentRef(environment=pb.Environment(task=[math.nan] * 102))},
        "environment.environment.task",
        "non-finite",
    ),
    (
        "missing feature",
        {"weights": [with_weights({k: v for k, v in LAVA_TRUE.items() if k != "lava"})]},
        'weights[0].weights["lava"]',
        "missing weight",
    ),
    (
        "inactive feature",
        {"weights": [with_weights(LAVA_TRUE), with_weights({**LAVA_TRUE, "near_lava": 1.0})]},
        'weights[1].weights["near_lava"]',
        "not active",
    ),
    ("weight 0", {"weights": [with_weights({**LAVA_TRUE, "dirt": 0.0})]}, 'weights[0].weights["dirt"]', "positive"),
    ("long label", {"weights": [with_weights(LAVA_TRUE, "q" * 101)]}, "weights[0].label", "at most 100 characters"),
]


@pytest.mark.parametrize("fields, path, reason", [c[1:] for c in PLAN_CASES], ids=[c[0] for c in PLAN_CASES])
def test_plan_trajectories_refusals_name_their_field(lavaland, fields, path, reason):
    client, session = lavaland
    request = plan_request(session.session_id, **{k: v for k, v in fields.items() if v is not None})
    if fields.get("environment", 0) is None:
        request.ClearField("environment")
    error = refusal(lambda: client.stub.PlanTrajectories(request))
    assert error.code() == grpc.StatusCode.INVALID_ARGUMENT, error.details()
    assert [p for p, _ in field_violations(error)] == [path]
    assert reason in error.details()


def test_get_scene_refusals(lavaland):
    client, session = lavaland
    stub, sid = client.stub, session.session_id
    error = refusal(lambda: stub.GetScene(pb.GetSceneRequest(session_id=sid)))
    assert error.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert [p for p, _ in field_violations(error)] == ["environment"]
    bad_map = pb.EnvironmentRef(environment=pb.Environment(task=[7.0] * 102))
    error = refusal(lambda: stub.GetScene(pb.GetSceneRequest(session_id=sid, environment=bad_map)))
    assert [p for p, _ in field_violations(error)] == ["environment.environment.task"]
    assert "terrain codes" in error.details()
    error = refusal(lambda: client.get_scene("nosuchsession", "env-0"))
    assert error.code() == grpc.StatusCode.NOT_FOUND


def test_plans_are_answered_while_a_long_proposal_runs(server):
    """A proposal holds its session's lock and the compute threads for seconds; plans of another
    session, and of its own, are answered meanwhile in milliseconds."""
    with ArdClient(server.address) as client, ArdClient(server.address) as other:
        busy = client.create_session(
            **{**SMALL, "world": "lavaland", "num_candidates": 256, "num_proposal_particles": 500}
        )
        calm = other.create_session(**{**SMALL, "world": "lavaland"})
        client.update_belief(busy.session_id, LAVA_BLIND, ["env-0"])
        for sid in (calm.session_id, busy.session_id):  # warm
            other.plan_trajectories(sid, "env-1", {"w": LAVA_TRUE})
        started = threading.Event()
        proposal: dict[str, float] = {}

        def propose():
            begun = time.perf_counter()
            client.propose_environment(busy.session_id, on_progress=lambda done, total: started.set())
            proposal["seconds"] = time.perf_counter() - begun
            proposal["end"] = time.perf_counter()

        thread = threading.Thread(target=propose)
        thread.start()
        assert started.wait(60)
        latencies = {calm.session_id: [], busy.session_id: []}
        while thread.is_alive() and len(latencies[calm.session_id]) < 20:
            for sid, seconds in latencies.items():
                begun = time.perf_counter()
                reply = other.plan_trajectories(sid, "env-1", {"w": LAVA_TRUE})
                if "end" not in proposal:  # answered while the proposal ran
                    seconds.append(time.perf_counter() - begun)
                assert len(reply.trajectories[0].positions) == 42
        thread.join()
        calm_ms = [s * 1000 for s in latencies[calm.session_id]]
        busy_ms = [s * 1000 for s in latencies[busy.session_id]]
        assert len(calm_ms) >= 3 and busy_ms, (calm_ms, proposal)
        print(
            f"proposal {proposal['seconds']:.1f} s; plans meanwhile (ms): other session median "
            f"{statistics.median(calm_ms):.1f}, max {max(calm_ms):.1f}; own session median "
            f"{statistics.median(busy_ms):.1f}"
        )
        # Queued behind the proposal, a plan would wait for all of it; on a quiet machine plans
        # meanwhile take milliseconds (the bounds leave room for a loaded one).
        assert max(calm_ms) < 1000 * proposal["seconds"] / 4
        for latencies_ms in (calm_ms, busy_ms):
            assert statistics.median(latencies_ms) < min(500, 1000 * proposal["seconds"] / 10)


def thread_niceness(pid: int) -> dict[int, tuple[str, int]]:
    """(OS thread name, niceness) of each thread of process `pid`, from /proc."""
    threads = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/stat") as stat, open(f"/proc/{pid}/task/{tid}/comm") as comm:
            fields = stat.read().rsplit(")", 1)[1].split()
            threads[int(tid)] = (comm.read().strip(), int(fields[16]))  # stat's 19th field: nice
    return threads


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread niceness is Linux's")
def test_background_threads_run_below_the_interactive_ones(tmp_path, capsys, monkeypatch):
    """Updates, proposals and evaluations run on compute threads `--compute-nice` below the rest;
    XLA's own execution threads, which interactive plans use too, keep the process's priority (JAX's
    client is started before the compute threads exist). (The suite's servers run at
    `--compute-nice 0`, tests/conftest.py; this one names its own.)"""
    from ard_pp_service.app import DEFAULT_COMPUTE_NICE, settings_from_args
    from ard_pp_service.launcher import start_server

    nice = 7
    running = start_server(str(tmp_path / "ard.sqlite"), "--warm-up", "none", "--compute-nice", str(nice))
    try:
        with ArdClient(running.address) as client:
            created = client.create_session(**{**SMALL, "world": "lavaland"})
            client.update_belief(created.session_id, LAVA_BLIND, ["env-0"])  # on a compute thread
            client.plan_trajectories(created.session_id, "env-1", {"w": LAVA_TRUE})  # on an interactive one
        pid = running.process.pid
        threads = thread_niceness(pid)
    finally:
        running.stop()
    base = threads[pid][1]  # the main thread's
    xla = [n for name, n in threads.values() if name.startswith(("tf_XLAEigen", "tf_XLAExecute"))]
    assert xla and set(xla) == {base}, threads
    compiling = [n for name, n in threads.values() if name.startswith("tf_XLACompile")]
    assert compiling and set(compiling) == {base + nice}, threads  # XLA's compiler: background work
    assert sum(n == base + nice for _, n in threads.values()) >= 1, threads
    assert sum(n == base for _, n in threads.values()) > len(xla), threads  # gRPC's, interactive ones

    monkeypatch.delenv("ARD_COMPUTE_NICE", raising=False)
    assert settings_from_args([]).compute_nice == DEFAULT_COMPUTE_NICE == 10
    assert settings_from_args(["--compute-nice", "3"]).compute_nice == 3
    with pytest.raises(SystemExit):
        settings_from_args(["--compute-nice", "20"])
    assert "--compute-nice must be in [0, 19]" in capsys.readouterr().err

    monkeypatch.delenv("ARD_ASYNC_DISPATCH", raising=False)
    assert settings_from_args([]).async_dispatch is False
    assert settings_from_args(["--async-dispatch"]).async_dispatch is True
    for value, expected in (("1", True), ("yes", True), ("False", False), ("off", False), ("0", False)):
        monkeypatch.setenv("ARD_ASYNC_DISPATCH", value)
        assert settings_from_args([]).async_dispatch is expected, value

    monkeypatch.delenv("ARD_HOLD_COMPUTE", raising=False)
    assert settings_from_args([]).hold_compute is True
    assert settings_from_args(["--no-hold-compute"]).hold_compute is False
    for value, expected in (("0", False), ("off", False), ("1", True), ("yes", True)):
        monkeypatch.setenv("ARD_HOLD_COMPUTE", value)
        assert settings_from_args([]).hold_compute is expected, value
    monkeypatch.setenv("ARD_HOLD_COMPUTE", "0")
    assert settings_from_args(["--hold-compute"]).hold_compute is True  # the flag over the variable


# Runs a long computation after `run_computations_inline(INLINE)` and prints whether its result was
# ready when the call returned: inline, the caller's thread computed it; dispatched, it is queued.
DISPATCH_AFTER_CONFIGURING = """
import sys
from ard_pp_service.app import run_computations_inline
run_computations_inline(sys.argv[1] == "inline")
import jax, jax.numpy as jnp

@jax.jit
def long(x):
    for _ in range(6):
        x = jnp.tanh(x @ x)
    return x

x = jnp.ones((1500, 1500), jnp.float32)
long(x).block_until_ready()  # compiled
print(long(x).is_ready())
"""


@pytest.mark.parametrize("mode, ready", [("inline", "True"), ("dispatched", "False")])
def test_the_server_computes_on_the_thread_that_asks(mode, ready):
    """`ard serve` makes JAX run each computation on its caller's thread (`--async-dispatch`: JAX's
    own queue), so a compute thread's computation runs at its priority and an interactive plan does
    not queue behind it."""
    result = subprocess.run(
        [sys.executable, "-c", DISPATCH_AFTER_CONFIGURING, mode],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},  # the CPU client's dispatch, whatever else is installed
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.split()[-1] == ready


# Compiles a program with many operations on the main thread (at the process's priority) after
# `start_jax`, and prints the CPU ticks of the threads at the base priority (other than the main
# thread, which traces and lowers) and of the lowered ones during the compilation.
COMPILE_AFTER_START_JAX = """
import os, threading
import jax, jax.numpy as jnp
from ard_pp_service.server import start_jax

def ticks():
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/stat") as handle:
                fields = handle.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[int(tid)] = (int(fields[11]) + int(fields[12]), int(fields[16]))
    return out

lowered = start_jax(5)
def many(x):
    for i in range(400):
        x = jnp.sin(x) * jnp.cos(x + i) + x[::-1]
    return x.sum()
before = ticks()
jax.jit(many).lower(jnp.ones(1000)).compile()
after = ticks()
main = threading.main_thread().native_id
spent = {tid: (t - before.get(tid, (0, 0))[0], nice) for tid, (t, nice) in after.items() if tid != main}
base = after[main][1]
print(len(lowered), sum(t for t, n in spent.values() if n == base), sum(t for t, n in spent.values() if n > base))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread niceness is Linux's")
def test_xla_compiles_below_the_interactive_threads_whoever_asks():
    """XLA compiles on a pool of its own that the first compilation starts (its priority is its
    starter's); after `start_jax` that pool runs at the compute threads' priority, so even a
    compilation asked for at the base priority does its work below it."""
    result = subprocess.run(
        [sys.executable, "-c", COMPILE_AFTER_START_JAX], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-2000:]
    lowered, at_base, below = map(int, result.stdout.split())
    assert lowered >= 1
    assert below >= 5, result.stdout  # the compiler's pool worked (ticks of 10 ms) ...
    assert at_base <= max(2, below // 10), result.stdout  # ... and almost nothing at the base priority


@pytest.fixture(scope="module")
def remote(tmp_path_factory):
    """`ard world serve --world lavaland` (a world with a scene), the JavaScript Lavaland (none) and
    an ard server that may dial both."""
    from ard_pp_service.launcher import start_server, start_world_server

    from .test_remote_world import start_js_world

    python_world, js_world = start_world_server("lavaland"), start_js_world()
    allowed = ["--allow-world-endpoint", python_world.address, "--allow-world-endpoint", js_world.address]
    ard = start_server(str(tmp_path_factory.mktemp("scenes") / "ard.sqlite"), "--warm-up", "none", *allowed)
    try:
        with ArdClient(ard.address) as client:
            yield client, python_world.address, js_world.address
    finally:
        ard.stop()
        python_world.stop()
        js_world.stop()


def test_a_remote_world_serves_its_scene_and_positions(remote, lavaland):
    client, python_world, _ = remote
    local_client, local = lavaland
    session = client.create_session(**{**SMALL, "world": f"grpc://{python_world}"})
    task = list(session.environments[0].environment.task)
    assert client.get_scene(session.session_id, "env-0") == local_client.get_scene(local.session_id, task)
    weights = {"true": LAVA_TRUE, "blind": LAVA_BLIND}
    remote_plan = client.plan_trajectories(session.session_id, "env-0", weights)
    local_plan = local_client.plan_trajectories(local.session_id, task, weights)
    for far, near in zip(remote_plan.trajectories, local_plan.trajectories):
        assert len(far.positions) == 42 and list(far.positions) == list(near.positions)
        assert dict(far.features) == dict(near.features) and dict(far.violations) == dict(near.violations)


def test_a_remote_world_without_a_scene_is_refused_and_plans_without_positions(remote):
    client, _, js_world = remote
    session = client.create_session(**{**SMALL, "world": f"grpc://{js_world}"})
    error = refusal(lambda: client.get_scene(session.session_id, "env-0"))
    assert error.code() == grpc.StatusCode.FAILED_PRECONDITION
    assert f"grpc://{js_world}" in error.details() and "Render" in error.details()
    (planned,) = client.plan_trajectories(session.session_id, "env-0", {"w": LAVA_TRUE}).trajectories
    assert not planned.positions and planned.features["target"] >= 0


def test_the_world_server_answers_describe_scene_and_positions(remote):
    from ard_pp_service.ard.v1 import world_pb2 as wpb
    from ard_pp_service.ard.v1 import world_pb2_grpc

    _, python_world, _ = remote
    world = make_world("lavaland")
    task = world.initial_tasks()[0]
    with grpc.insecure_channel(python_world) as channel:
        stub = world_pb2_grpc.WorldServiceStub(channel)
        assert stub.DescribeWorld(wpb.DescribeWorldRequest(), timeout=30).has_scene
        reply = stub.DescribeScene(wpb.DescribeSceneRequest(environment=task.tolist()), timeout=30)
        assert len(reply.scene.shapes) == 101 and reply.scene.horizon == 20
        error = refusal(lambda: stub.DescribeScene(wpb.DescribeSceneRequest(environment=[1.0] * 5), timeout=30))
        assert error.code() == grpc.StatusCode.INVALID_ARGUMENT
        vector = [LAVA_TRUE[f] for f in world.features] + [0.0]  # near_lava: 0
        request = wpb.PlanRequest(
            features=[*world.features, "near_lava"],
            weights=vector * 2,
            environments=wpb.PlanEnvironments(values=wpb.EnvironmentValues(values=np.tile(task, 2).tolist())),
            layout=wpb.PLAN_LAYOUT_PAIRS,
            include_positions=True,
        )
        (block,) = stub.Plan(request, timeout=30)
        expected = plan_trajectories(np.array([vector[:4]] * 2, np.float32), np.tile(task, (2, 1)), None, world)
        np.testing.assert_array_equal(
            np.array(block.positions).reshape(2, 21, 2), world.scene_positions(expected.states)
        )
        request.include_positions = False
        assert not next(iter(stub.Plan(request, timeout=30))).positions
