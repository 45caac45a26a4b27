"""Executors: a real local Ray cluster plans the same trajectories as the local executor, a worker
that dies mid-batch is retried, and without Ray installed the project still works."""

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest

from ard_pp.env.highway import TRUE_WEIGHTS, HighwayWorld
from ard_pp.executors import LocalExecutor, make_executor, using_executor
from ard_pp.plan import PAPER, plan_trajectories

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
    from ard_pp.executors import RayExecutor

    crashing = RayExecutor(crash_first_attempt_dir=str(tmp_path))  # joins the running cluster
    result = plan_trajectories(*batch, SMALL, executor=crashing)
    markers = list(tmp_path.iterdir())
    assert len(markers) == 1, "the first attempt of chunk 0 should have killed its worker"
    assert_same_plans(result, local_result)


def test_the_default_executor_routes_acquisition_and_evaluation_planning(batch, local_result, ray_executor):
    """Code that calls plan_trajectories without an executor (evidence, acquisition, evaluation)
    uses the configured default."""
    from ard_pp.evaluate import build_deploy_reference

    with using_executor(ray_executor):
        reference = build_deploy_reference(HighwayWorld(), SMALL, tasks=batch[1][:6])
    local = build_deploy_reference(HighwayWorld(), SMALL, tasks=batch[1][:6])
    np.testing.assert_allclose(reference.true_rewards, local.true_rewards, rtol=1e-5, atol=1e-5)


def test_unknown_executor_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown executor 'spark'"):
        make_executor("spark")


def test_without_ray_the_project_plans_locally_and_says_how_to_get_ray(tmp_path):
    script = tmp_path / "no_ray.py"
    script.write_text(
        "import sys\n"
        "sys.modules['ray'] = None  # as if the extra were not installed\n"
        "import numpy as np\n"
        "from ard_pp.env.highway import INITIAL_TASKS, TRUE_WEIGHTS\n"
        "from ard_pp.executors import make_executor\n"
        "from ard_pp.plan import PAPER, plan_trajectories\n"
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
