"""Shared fixtures: one world and one planner preset per session, so jitted code is compiled once.

Compiled code is also shared between processes: the run's controller makes one JAX compilation
cache folder and hands it, through the environment, to both xdist workers and to every process the
tests start (`ard` subprocesses, servers, Ray workers), so a function compiled by one is loaded by
the others (18 min 13 s -> 15 min 25 s for `make test` here). The folder is new per run, so a run
here times what a clean CI checkout does.
"""

import os
import shutil
import tempfile

import jax
import numpy as np
import pytest

import ard_pp
from ard_pp.env.highway import HighwayWorld

jax.config.update("jax_platforms", "cpu")

CACHE_VARIABLES = ("JAX_COMPILATION_CACHE_DIR", "ARD_COMPILATION_CACHE")  # JAX's own; `ard serve`'s
CACHE_KEY = pytest.StashKey[str]()
# Stored from 0.1 s on: the planner's buckets and the inference kernels compile in about that.
MIN_COMPILE_SECONDS = 0.1


def pytest_configure(config: pytest.Config) -> None:
    if not hasattr(config, "workerinput") and "JAX_COMPILATION_CACHE_DIR" not in os.environ:
        folder = tempfile.mkdtemp(prefix="ard-pp-tests-jax-")
        config.stash[CACHE_KEY] = folder  # the controller removes it at the end
        for name in CACHE_VARIABLES:
            os.environ.setdefault(name, folder)
    # The same thresholds for the processes the tests start (JAX reads them from the environment).
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", str(MIN_COMPILE_SECONDS))
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
    # The servers the tests start keep their background threads at normal priority: beside the
    # other pytest worker's compiles a niced service would get a small share of a core and every
    # service test would wait on it (`ard serve --compute-nice`; tested with its own server).
    os.environ.setdefault("ARD_COMPUTE_NICE", "0")
    ard_pp.enable_compilation_cache(os.environ["JAX_COMPILATION_CACHE_DIR"], min_compile_seconds=MIN_COMPILE_SECONDS)


def pytest_unconfigure(config: pytest.Config) -> None:
    folder = config.stash.get(CACHE_KEY, None)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)


# The longest files first (their seconds in `make test` here, 2026-12-22, compiled at XLA's
# optimisation level 0 as `make test` does, from 65 down to 14). `make test` runs two workers with
# `--dist loadfile --no-loadscope-reorder`: each takes the next file in this order when it is done,
# so the long files start early and the short ones fill the end (xdist's own order, most tests
# first, left files of 4 tests and 30-50 s to the end, when the other worker had nothing left to
# do). Files not named follow, those with more tests first (xdist's own heuristic).
LONGEST_FIRST = (
    "tests/test_infer.py",
    "tests/test_worlds_stack.py",
    "tests/test_lavaland_inference.py",
    "tests/rpc/test_service.py",
    "tests/test_plan.py",
    "tests/rpc/test_remote_world.py",
    "tests/test_executors.py",
    "tests/test_design.py",
    "tests/rpc/test_scenes_and_plans.py",
    "tests/studio/test_api.py",
    "tests/test_experiment.py",
    "tests/studio/test_studies.py",
    "tests/studio/test_page.py",
    "tests/test_kernel_api.py",
    "tests/test_process_executor.py",
    "tests/rpc/test_security_and_clients.py",
    "tests/test_deploy.py",
    "tests/rpc/test_plugin_world.py",
    "tests/studio/test_untrusted_world.py",
    "tests/test_readme.py",
    "tests/test_diagnostics.py",
    "tests/test_smc_kernels.py",
)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    rank = {path: i for i, path in enumerate(LONGEST_FIRST)}
    files = [item.nodeid.split("::", 1)[0] for item in items]
    count = {path: files.count(path) for path in set(files)}
    order = {id(item): (rank.get(path, len(rank)), -count[path]) for item, path in zip(items, files)}
    items.sort(key=lambda item: order[id(item)])  # stable: a file's tests keep their order


@pytest.fixture(scope="session")
def world() -> HighwayWorld:
    return HighwayWorld()


@pytest.fixture(scope="session")
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def fast_planner():
    """A cheap planner for tests of what sits on top of planning (compiled once per session): the
    highway's `quick` preset, which the service tests' sessions name too (one compilation for both)."""
    from ard_pp.env.highway import PRESETS

    return PRESETS["quick"]


@pytest.fixture(scope="session")
def augmented_run(tmp_path_factory):
    """(world, spec, record): a tiny Lavaland design run whose designer forgot lava and adds it after
    the first proposal (`RunSpec.add_feature`); used by the experiment's and the deploy benchmark's tests."""
    from ard_pp.env import make_world
    from ard_pp.experiment import PRESETS_BY_NAME, RunSpec, run_experiment

    world = make_world("lavaland", features=("target", "dirt", "grass"))
    spec = RunSpec(0, "random", "independent", add_feature="lava", add_after=1)
    path = tmp_path_factory.mktemp("augmented") / "runs.json"
    record = run_experiment([spec], PRESETS_BY_NAME["tiny"], str(path), log=lambda m: None, world=world)
    return world, spec, record
