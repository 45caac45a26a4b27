"""`ProcessExecutor`: planning in worker processes at a lower CPU priority plans what the local
executor plans, survives a killed worker, and serves `ard serve --executor processes`."""

import dataclasses
import os
import signal
import sys
import threading
import time
import types

import numpy as np
import pytest

from ard_pp.env.highway import INITIAL_TASKS, TRUE_WEIGHTS
from ard_pp.env.lavaland import LavalandWorld
from ard_pp.executors import LocalExecutor, make_executor
from ard_pp.plan import plan_trajectories
from ard_pp.process_executor import ProcessExecutor, ship
from ard_pp_service.launcher import SMALL_SESSION, start_server

from .slow_world import DELAY_S, SlowLavaland

NICE = 5
# The highway planner's float32 results in a worker against this process's: the same program on
# the same inputs (loaded from the run's compilation cache, or compiled anew in the worker, which may
# order floating-point sums otherwise); 1e-5 relative is a few float32 roundings of numbers of order 1-100.
HIGHWAY_RTOL, HIGHWAY_ATOL = 1e-5, 1e-4


@pytest.fixture(scope="module")
def executor():
    with ProcessExecutor(num_workers=2, nice=NICE) as running:
        assert running.wait_ready(120)
        yield running


@pytest.fixture(scope="module")
def lavaland():
    world = LavalandWorld()
    tasks = world.devel_tasks()[:12]
    weights = np.random.default_rng(3).normal(size=(len(tasks), len(world.features))).astype(np.float32)
    return world, weights, tasks, plan_trajectories(weights, tasks, None, world, executor=LocalExecutor())


def assert_same_plans(got, expected):
    for name in ("controls", "states", "features"):
        np.testing.assert_array_equal(getattr(got, name), getattr(expected, name), err_msg=name)
    assert got.violations.keys() == expected.violations.keys()
    for name in expected.violations:
        np.testing.assert_array_equal(got.violations[name], expected.violations[name], err_msg=name)


def test_workers_run_below_this_process_and_are_made_by_name(executor):
    pids = executor.worker_pids()
    assert len(pids) == 2
    own = os.getpriority(os.PRIO_PROCESS, 0)
    assert all(os.getpriority(os.PRIO_PROCESS, pid) == own + NICE for pid in pids)
    assert executor.pieces_for(None) == executor.parallelism == 2
    with pytest.raises(ValueError, match="nice must be in"):
        ProcessExecutor(nice=20)
    assert make_executor("processes", num_workers=1, nice=1).name == "processes"  # (shut down on collection)


def test_lavaland_plans_exactly_what_the_local_executor_plans(executor, lavaland):
    world, weights, tasks, expected = lavaland
    assert_same_plans(plan_trajectories(weights, tasks, None, world, executor=executor), expected)


@pytest.mark.parametrize("threads", [1, 2])
def test_workers_with_their_own_thread_counts_plan_the_same(threads, lavaland):
    # 1: XLA single-threaded (a flag in the worker's XLA_FLAGS); 2: BLAS's pools only (XLA has no
    # size flag: an XLA_FLAGS entry naming one made every worker exit at JAX's start).
    world, weights, tasks, expected = lavaland
    with ProcessExecutor(num_workers=1, nice=NICE, threads_per_worker=threads) as running:
        assert running.wait_ready(120)
        assert_same_plans(plan_trajectories(weights, tasks, None, world, executor=running), expected)


def test_highway_quick_plans_match_within_float32_tolerance(executor, world, fast_planner):
    weights = np.tile(TRUE_WEIGHTS, (2, 1)) * np.array([[1.0], [0.5]], np.float32)
    tasks = np.asarray(INITIAL_TASKS, np.float32)
    expected = plan_trajectories(weights, tasks, fast_planner, world, executor=LocalExecutor())
    got = plan_trajectories(weights, tasks, fast_planner, world, executor=executor)
    for name in ("controls", "states", "features"):
        np.testing.assert_allclose(
            getattr(got, name), getattr(expected, name), rtol=HIGHWAY_RTOL, atol=HIGHWAY_ATOL, err_msg=name
        )
    for name in expected.violations:
        np.testing.assert_array_equal(got.violations[name], expected.violations[name], err_msg=name)


def test_a_planner_that_does_not_pickle_plans_in_this_process(executor, world, fast_planner):
    # No preset of that name, and its optax transform is a closure: it cannot go to a worker.
    custom = dataclasses.replace(fast_planner, name="custom")
    assert ship(world, custom) is None and ship(world, fast_planner) is not None
    tasks = np.asarray(INITIAL_TASKS[:1], np.float32)
    got = plan_trajectories(TRUE_WEIGHTS[None], tasks, custom, world, executor=executor)
    expected = plan_trajectories(TRUE_WEIGHTS[None], tasks, fast_planner, world, executor=LocalExecutor())
    np.testing.assert_array_equal(got.controls, expected.controls)


def test_a_world_the_workers_cannot_rebuild_plans_in_this_process(executor, lavaland):
    # A world class whose module exists only in this process: it pickles here, and fails to load there.
    module = types.ModuleType("ard_pp_tests_parent_only")
    here_only = type("HereOnly", (LavalandWorld,), {"__module__": module.__name__})
    module.HereOnly = here_only
    sys.modules[module.__name__] = module
    try:
        world, weights, tasks, expected = lavaland
        local = here_only()
        assert ship(local, local.default_planner) is not None
        got = plan_trajectories(weights[:1], tasks[:1], None, local, executor=executor)
        np.testing.assert_array_equal(got.states, expected.states[:1])
    finally:
        del sys.modules[module.__name__]


def test_a_worker_killed_mid_chunk_is_replaced_and_its_chunk_planned_again(executor, lavaland):
    _, weights, tasks, expected = lavaland
    slow = SlowLavaland()
    plan_trajectories(weights[:2], tasks[:2], None, slow, executor=executor)  # both workers know the world
    before = executor.worker_pids()
    result = {}

    def plan_on_a_lowered_thread():
        # As a server's compute thread: the replacement workers it spawns inherit its niceness.
        thread = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, thread, os.getpriority(os.PRIO_PROCESS, thread) + 3)
        result.update(plans=plan_trajectories(weights, tasks, None, slow, executor=executor))

    planning = threading.Thread(target=plan_on_a_lowered_thread)
    planning.start()
    time.sleep(DELAY_S / 3)  # a chunk is in its pause now (the first of a new bucket goes alone)
    # One dead worker breaks the pool (the others are ended too): the chunks in flight fail, and are retried.
    os.kill(before[0], signal.SIGKILL)
    planning.join(timeout=120)
    assert_same_plans(result["plans"], expected)
    after = executor.worker_pids()
    assert len(after) == 2 and not set(after) & set(before)
    own = os.getpriority(os.PRIO_PROCESS, 0)
    assert all(os.getpriority(os.PRIO_PROCESS, pid) == own + NICE for pid in after)  # not own + 3 + NICE


def workers_of(pid: int) -> list[int]:
    """The spawned worker processes among `pid`'s children (not multiprocessing's resource tracker)."""
    with open(f"/proc/{pid}/task/{pid}/children") as handle:
        children = [int(child) for child in handle.read().split()]
    workers = []
    for child in children:
        with open(f"/proc/{child}/cmdline", "rb") as handle:
            if b"spawn_main" in handle.read():
                workers.append(child)
    return workers


def test_a_service_with_worker_processes_answers_a_design_loop(tmp_path):
    from ard_pp_service.client import ArdClient

    running = start_server(
        str(tmp_path / "ard.sqlite"), "--warm-up", "none", "--executor", "processes", "--executor-workers", "1"
    )
    try:
        assert "executor processes" in running.log()
        workers = workers_of(running.process.pid)
        assert len(workers) == 1
        with ArdClient(running.address) as client:
            created = client.create_session(**{**SMALL_SESSION, "world": "lavaland", "mode": "joint"})
            sid = created.session_id
            proxy = {"target": 1.0, "dirt": 0.1, "grass": 0.4, "lava": 0.01}
            assert client.update_belief(sid, proxy, ["env-0"]).version == 1
            proposal = client.propose_environment(sid, top_k=1).proposals[0]
            assert client.update_belief(sid, proxy, [proposal.environment_id]).version == 2
            plans = client.plan_trajectories(sid, "env-0", {"proxy": proxy}, num_posterior_samples=2)
            assert len(plans.trajectories) == 3
        # The worker has planned by now, at the default 10 below the server (started at this process's priority).
        assert os.getpriority(os.PRIO_PROCESS, workers[0]) == os.getpriority(os.PRIO_PROCESS, 0) + 10
    finally:
        running.stop()
    assert running.process.returncode == 0
    deadline = time.monotonic() + 30
    while any(os.path.exists(f"/proc/{pid}") for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(os.path.exists(f"/proc/{pid}") for pid in workers)  # stopped with the server


def test_serve_flags_choose_the_executor_and_refuse_bad_values(capsys, monkeypatch):
    for variable in ("ARD_EXECUTOR", "ARD_EXECUTOR_WORKERS", "ARD_EXECUTOR_NICE"):
        monkeypatch.delenv(variable, raising=False)
    from ard_pp.process_executor import DEFAULT_NICE
    from ard_pp_service.app import DEFAULT_EXECUTOR_NICE, settings_from_args

    assert DEFAULT_EXECUTOR_NICE == DEFAULT_NICE  # `ard serve` keeps its own copy (it imports no JAX)
    settings = settings_from_args(["--executor", "processes", "--executor-workers", "3", "--executor-nice", "4"])
    assert (settings.planner_executor, settings.executor_workers, settings.executor_nice) == ("processes", 3, 4)
    assert settings_from_args([]).planner_executor == "local"
    for bad in (["--executor-nice", "20"], ["--executor-workers", "0"], ["--executor", "threads"]):
        with pytest.raises(SystemExit):
            settings_from_args(bad)
    assert "--executor-nice must be in [0, 19]" in capsys.readouterr().err
