"""Executors: a real local Ray cluster plans the same trajectories as the local executor, a worker
that dies mid-batch is retried, an executor passed explicitly reaches every planning call (and the
deprecated context-local default neither leaks nor outranks it), and without Ray installed the
project still works."""

import asyncio
import contextvars
import dataclasses
import os
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from ard_pp import design
from ard_pp.acquire import AcquisitionConfig
from ard_pp.env.highway import PAPER, TRUE_WEIGHTS, HighwayWorld
from ard_pp.env.lavaland import ExactPlanner, LavalandWorld
from ard_pp.executors import (
    LocalExecutor,
    configure_from_args,
    default_executor,
    executor_from_args,
    make_executor,
    resolve_executor,
    set_default_executor,
    using_executor,
)
from ard_pp.infer import SIRConfig
from ard_pp.model import ModelConfig
from ard_pp.plan import plan_trajectories
from tests.dying_world import DiesOnceWorld

# ray.init starts its processes with fork + exec, which is safe; JAX warns about any fork.
pytestmark = pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")

# Small buckets so a batch of 40 becomes several chunks, spread over the workers.
SMALL = dataclasses.replace(PAPER, num_steps=20, chunk_sizes=(1, 8), name="test-executors")


@pytest.fixture(scope="module")
def batch():
    tasks = HighwayWorld().deploy_tasks()[::2000][:40]
    rng = np.random.default_rng(3)
    weights = (TRUE_WEIGHTS * np.exp(rng.normal(scale=0.5, size=(len(tasks), 6)))).astype(np.float32)
    return weights, tasks


@pytest.fixture(scope="module")
def local_result(batch):
    return plan_trajectories(*batch, SMALL, executor=LocalExecutor())


@pytest.fixture(scope="module")
def ray_executor():
    pytest.importorskip("ray")
    from ard_pp.executors import RayExecutor

    # The project root on the workers' path too, whatever the test runner's working folder.
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    executor = RayExecutor(init_kwargs={"num_cpus": 2, "runtime_env": {"env_vars": {"PYTHONPATH": root}}})
    yield executor
    executor.shutdown()


def assert_same_plans(a, b):
    np.testing.assert_allclose(a.controls, b.controls, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(a.features, b.features, rtol=1e-5, atol=1e-5)
    for name in a.violations:
        np.testing.assert_array_equal(a.violations[name], b.violations[name])


def test_ray_executor_plans_what_the_local_executor_plans(batch, local_result, ray_executor):
    seen = []
    result = plan_trajectories(*batch, SMALL, executor=ray_executor, progress=lambda d, t: seen.append((d, t)))
    assert_same_plans(result, local_result)
    assert seen[-1] == (40, 40) and len(seen) >= 5  # one report per chunk


def test_ray_and_threads_plan_lavaland_exactly_alike(ray_executor):
    """Executors chunk any world's planning: Lavaland's exact plans are bit-identical everywhere."""
    from ard_pp.env.lavaland import ExactPlanner, LavalandWorld

    world, planner = LavalandWorld(), ExactPlanner(chunk_sizes=(1, 8))
    tasks = world.devel_tasks()[:40]
    weights = np.exp(np.random.default_rng(4).normal(size=(40, 4))).astype(np.float32)
    local = plan_trajectories(weights, tasks, planner, world, executor=LocalExecutor(num_threads=2))
    remote = plan_trajectories(weights, tasks, planner, world, executor=ray_executor)
    np.testing.assert_array_equal(remote.states, local.states)
    np.testing.assert_array_equal(remote.features, local.features)


def test_a_worker_that_dies_mid_batch_is_retried(batch, local_result, ray_executor, tmp_path):
    """The fault comes from a test-only world: its first chunk kills the Ray worker planning it
    (os._exit), Ray retries that chunk elsewhere, and the batch equals the local executor's."""
    marker = tmp_path / "died"
    world = DiesOnceWorld(HighwayWorld(), str(marker))
    result = plan_trajectories(*batch, SMALL, world, executor=ray_executor)
    assert marker.exists(), "the first chunk should have killed its worker"
    assert int(marker.read_text()) != os.getpid(), "the chunk must have died in a Ray worker, not here"
    assert_same_plans(result, local_result)


def test_an_explicit_executor_routes_evaluation_planning(batch, ray_executor):
    from ard_pp.evaluate import build_deploy_reference

    reference = build_deploy_reference(HighwayWorld(), SMALL, tasks=batch[1][:6], executor=ray_executor)
    local = build_deploy_reference(HighwayWorld(), SMALL, tasks=batch[1][:6], executor=LocalExecutor())
    np.testing.assert_allclose(reference.true_rewards, local.true_rewards, rtol=1e-5, atol=1e-5)


class RecordingExecutor(LocalExecutor):
    """A LocalExecutor that records the thread and world of every batch it is given."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.calls: list[tuple[str, str, int]] = []
        self._lock = threading.Lock()

    def map_chunks(self, world, config, weights, tasks, chunks, on_chunk_done=None):
        with self._lock:
            self.calls.append((threading.current_thread().name, world.name, len(weights)))
        return super().map_chunks(world, config, weights, tasks, chunks, on_chunk_done)


LAVA = LavalandWorld()
LAVA_PLANNER = ExactPlanner(chunk_sizes=(1, 8, 64))


def lavaland_config() -> design.DesignConfig:
    return design.DesignConfig(
        world=LAVA,
        model=ModelConfig(num_normalisers=40, mode="joint"),
        planner=LAVA_PLANNER,
        inference=SIRConfig(num_particles=300, rejuvenation_steps=1),
        acquisition=AcquisitionConfig(num_candidates=4, num_particles=8),
    )


def small_lavaland_batch():
    tasks = LAVA.devel_tasks()[:12]
    weights = np.exp(np.random.default_rng(5).normal(size=(len(tasks), 4))).astype(np.float32)
    return weights, tasks


def test_every_design_step_plans_on_the_executor_it_is_given():
    """update, simulated_update, propose and evaluate hand the executor to every planning call
    (proxies, normalisers, proposal particles, deploy reference, evaluation), with the results of
    the executor used when none is given."""
    from ard_pp.evaluate import build_deploy_reference

    recording = RecordingExecutor(num_threads=2)
    session = design.start_session(lavaland_config(), seed=1)
    initial = LAVA.initial_tasks()
    steps = {}
    for name, executor in (("explicit", recording), ("default", None)):
        s = design.update(session, np.array([1.0, 0.1, 0.4, 0.01], np.float32), initial[:1], executor=executor)
        s = design.simulated_update(s, initial[1:], executor=executor)
        proposal = design.propose(s, "max_info", executor=executor)
        reference = build_deploy_reference(LAVA, LAVA_PLANNER, num_tasks=8, executor=executor)
        report = design.evaluate(s, reference, num_samples=4, executor=executor)
        steps[name] = (s.posterior.mean(), proposal.scores, report["posterior"].mean_regret)
        if name == "explicit":
            # proxy + normalisers (update), normalisers + proxy (simulated update), particles,
            # reference, posterior and proxy evaluations: nothing planned elsewhere.
            assert len(recording.calls) >= 7, recording.calls
            recorded = len(recording.calls)
    assert len(recording.calls) == recorded, "planning without an executor must not reach another one"
    for explicit, default in zip(steps["explicit"], steps["default"]):
        np.testing.assert_allclose(explicit, default, rtol=1e-6)


def test_the_session_manager_plans_on_its_executor_from_its_compute_threads(tmp_path):
    """The server's compute threads plan through the executor the server was configured with."""
    from ard_pp_service.ard.v1 import ard_pb2 as pb
    from ard_pp_service.schemas import SessionSpec, UpdateSpec
    from ard_pp_service.sessions import SessionManager
    from ard_pp_service.storage import Storage

    recording = RecordingExecutor(num_threads=1)
    pool = ThreadPoolExecutor(2, thread_name_prefix="test-compute")
    manager = SessionManager(Storage(str(tmp_path / "ard.sqlite")), pool, planning_executor=recording)
    # The service tests' session sizes (launcher.SMALL_SESSION): programs a run has compiled already.
    spec = SessionSpec(world="lavaland", num_normalisers=60, num_particles=400, rejuvenation_steps=2)

    async def one_update():
        live = await manager.create("", spec)
        task = tuple(map(float, LAVA.initial_tasks()[0]))
        update = UpdateSpec(proxy={"target": 1.0, "dirt": 0.1, "grass": 0.4, "lava": 0.01}, tasks=(task,))
        # The stored reply is an UpdateBeliefResponse (the manager reads back the environments it names).
        reply = lambda *a: pb.UpdateBeliefResponse().SerializeToString()  # noqa: E731
        await manager.update("", live.session_id, update, "u0", None, reply)

    try:
        asyncio.run(one_update())
    finally:
        pool.shutdown(wait=True)
    assert recording.calls, "the update planned nowhere near the configured executor"
    assert all(thread.startswith("test-compute") for thread, _, _ in recording.calls), recording.calls


# --- the deprecated shims ------------------------------------------------------------------------


def in_fresh_context(fn, *args):
    """Run fn in a copy of the current context, so a shim's ContextVar write cannot reach other tests."""
    return contextvars.copy_context().run(fn, *args)


def test_the_deprecated_shims_warn():
    args = type("Args", (), {"executor": "local", "ray_address": None, "workers": 2})()

    def use_all():
        with pytest.warns(DeprecationWarning, match="set_default_executor is deprecated"):
            set_default_executor(LocalExecutor())
        with pytest.warns(DeprecationWarning, match="default_executor is deprecated"):
            assert isinstance(default_executor(), LocalExecutor)
        with pytest.warns(DeprecationWarning, match="using_executor is deprecated"):
            with using_executor(LocalExecutor()):
                pass
        with pytest.warns(DeprecationWarning, match="configure_from_args is deprecated"):
            assert configure_from_args(args).num_threads == 2

    in_fresh_context(use_all)
    built = executor_from_args(args)  # the explicit replacement: builds, sets nothing
    assert isinstance(built, LocalExecutor) and built.num_threads == 2
    assert type(resolve_executor()) is LocalExecutor and resolve_executor() is not built


def test_using_executor_reaches_calls_without_an_executor_but_not_other_threads_or_contexts():
    weights, tasks = small_lavaland_batch()
    recording, explicit = RecordingExecutor(num_threads=1), RecordingExecutor(num_threads=1)

    def plan(executor=None):
        return plan_trajectories(weights, tasks, LAVA_PLANNER, LAVA, executor=executor)

    def inside():
        with pytest.warns(DeprecationWarning):
            block = using_executor(recording)
            block.__enter__()
        try:
            plan()
            assert len(recording.calls) == 1  # a call without an executor uses the shim's
            plan(explicit)
            assert len(recording.calls) == 1 and len(explicit.calls) == 1  # an explicit one wins
            # A thread started inside the block does not inherit the ContextVar: it plans locally.
            thread = threading.Thread(target=plan)
            thread.start()
            thread.join()
            assert len(recording.calls) == 1
            # ... unless the work is submitted with the context (what the server's _run does).
            with ThreadPoolExecutor(1) as pool:
                pool.submit(contextvars.copy_context().run, plan).result()
            assert len(recording.calls) == 2
        finally:
            block.__exit__(None, None, None)
        plan()  # after the block: back to a fresh LocalExecutor
        assert len(recording.calls) == 2

    in_fresh_context(inside)

    def set_it():
        with pytest.warns(DeprecationWarning):
            set_default_executor(recording)
        plan()

    in_fresh_context(set_it)
    assert len(recording.calls) == 3
    plan()  # the set_default_executor in the other context did not leak into this one
    assert len(recording.calls) == 3
    assert type(resolve_executor()) is LocalExecutor


def test_unknown_executor_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown executor 'spark'"):
        make_executor("spark")


def test_without_ray_the_project_plans_locally_and_says_how_to_get_ray(tmp_path):
    script = tmp_path / "no_ray.py"
    script.write_text(
        "import sys\n"
        "sys.modules['ray'] = None  # as if the extra were not installed\n"
        "import numpy as np\n"
        "from ard_pp.env.highway import INITIAL_TASKS, PAPER, TRUE_WEIGHTS\n"
        "from ard_pp.executors import make_executor\n"
        "from ard_pp.plan import plan_trajectories\n"
        "import dataclasses\n"
        "result = plan_trajectories(TRUE_WEIGHTS, INITIAL_TASKS[0], dataclasses.replace(PAPER, num_steps=5))\n"
        "assert result.controls.shape == (1, 10, 2)\n"
        "try:\n"
        "    make_executor('ray')\n"
        "except ImportError as error:\n"
        "    print(error)\n"
    )
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, check=True)
    assert "pip install 'ard-pp[ray]'" in out.stdout
