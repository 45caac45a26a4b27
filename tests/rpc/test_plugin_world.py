"""A world of one's own, as a user brings it: the example distribution in examples/point-mass-world is
pip-installed (into a temporary folder on the path, never into the project's environment), found
through the entry-point group `ard_pp.worlds` by `ard worlds` and by a real `ard serve`, and used for
a design loop through the Python client."""

import importlib
import json
import os
import subprocess
import sys
import sysconfig
from importlib.metadata import distributions, entry_points
from pathlib import Path

import grpc
import pytest

from ard_pp_service.client import ArdClient, field_violations
from ard_pp_service.launcher import SMALL_SESSION

from .server_helpers import ROOT, start_server

EXAMPLE = Path(ROOT) / "examples" / "point-mass-world"
PACKAGE = "ard_pp_point_mass"
WORLD = "point-mass"
ARD = os.path.join(os.path.dirname(sys.executable), "ard")
# Small enough that the test measures the plumbing, not the inference.
SESSION = {
    **SMALL_SESSION,
    "world": WORLD,
    "mode": "joint",
    "num_normalisers": 60,
    "num_particles": 400,
    "num_candidates": 8,
    "num_proposal_particles": 16,
}


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory):
    """The example pip-installed into a temporary folder, on `sys.path` for this module only.

    Never into the project's environment: there it would stay behind and show up in `ard worlds`.
    Yields the folder; subprocesses get it through PYTHONPATH (`plugin_env`)."""
    target = tmp_path_factory.mktemp("plugin-site")
    install = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--target",
            str(target),
            str(EXAMPLE),
        ],
        capture_output=True,
        text=True,
    )
    assert install.returncode == 0, f"pip install {EXAMPLE} failed:\n{install.stdout}\n{install.stderr}"
    sys.path.insert(0, str(target))
    importlib.invalidate_caches()
    try:
        yield target
    finally:
        sys.path.remove(str(target))
        for name in [name for name in sys.modules if name == PACKAGE or name.startswith(PACKAGE + ".")]:
            del sys.modules[name]
        importlib.invalidate_caches()


@pytest.fixture(scope="module")
def plugin_env(plugin_path):
    """Our environment with the temporary install first on PYTHONPATH, for `ard` subprocesses."""
    paths = [str(plugin_path), *filter(None, [os.environ.get("PYTHONPATH")])]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}


@pytest.fixture(scope="module")
def installed(plugin_path):
    """The plug-in world, found through its entry point in the temporary install."""
    point = next(p for p in entry_points(group="ard_pp.worlds") if p.name == WORLD)
    assert point.dist is not None and Path(str(point.dist.locate_file(""))).resolve() == plugin_path.resolve()
    from ard_pp.env import make_world

    return make_world(WORLD)


def test_the_suite_leaves_the_project_environment_alone(plugin_path):
    """The example is registered by the temporary install only, not in the interpreter's own site."""
    site = [sysconfig.get_paths()[key] for key in ("purelib", "platlib")]
    in_site = {point.name for dist in distributions(path=site) for point in dist.entry_points}
    assert WORLD not in in_site
    assert WORLD in {point.name for point in entry_points(group="ard_pp.worlds")}


@pytest.fixture(scope="module")
def plugin_server(installed, plugin_env, tmp_path_factory):
    # Warm up what this server serves (the plug-in world), not the highway.
    running = start_server(str(tmp_path_factory.mktemp("plugin") / "ard.sqlite"), "--warm-up", WORLD, env=plugin_env)
    yield running
    running.stop()


@pytest.fixture()
def plugin_client(plugin_server):
    with ArdClient(plugin_server.address) as connection:
        yield connection


def test_ard_worlds_lists_the_installed_world(installed, plugin_env):
    listed = subprocess.run(
        [ARD, "worlds", "--json"], check=True, capture_output=True, text=True, timeout=300, env=plugin_env
    )
    rows = {row["name"]: row for row in json.loads(listed.stdout)}
    assert {"highway", "lavaland", WORLD} <= set(rows)
    row = rows[WORLD]
    assert "error" not in row, row.get("error")
    assert row["entry_point"] == "ard_pp_point_mass.world:PointMassWorld"
    assert row["task_dim"] == 4
    assert row["task_fields"] == ["goal_x", "goal_y", "obstacle_x", "obstacle_y"]
    assert row["features"] == ["goal", "obstacle", "effort"] and row["extra_features"] == ["bias"]
    assert row["violations"] == ["collision", "far_from_goal"]
    assert row["true_weights"] == {"goal": 1.0, "obstacle": 2.0, "effort": 0.2}
    assert row["reward_min"] == pytest.approx(-68.0)
    assert (row["num_initial"], row["num_devel"], row["num_deploy"]) == (2, 2000, 500)
    assert row["difficulty"] and row["can_draw"]
    assert row["planners"] == ["adam-60", "multistart-5x60"]


def test_a_design_loop_on_the_plugin_world(plugin_client, installed):
    world = installed
    session = plugin_client.create_session(**SESSION, initial_environments=world.initial_tasks().tolist())
    assert session.config.world == WORLD
    assert list(session.config.features) == list(world.features)
    assert [e.environment_id for e in session.environments] == ["env-0", "env-1"]

    # The designer's proxy underweights the obstacle, which the initial environments never show.
    proxy = {"goal": 1.0, "obstacle": 0.3, "effort": 0.2}
    first = plugin_client.update_belief(session.session_id, proxy, ["env-0"])
    assert first.version == 1
    assert [f.feature for f in first.summary.features] == list(world.features)

    result = plugin_client.propose_environment(session.session_id, acquisition="max_info")
    assert result.version == 1 and len(result.proposals) == 1
    proposal = result.proposals[0]
    assert len(proposal.environment.task) == 4
    assert proposal.environment_id.startswith("env-")

    second = plugin_client.update_belief(session.session_id, proxy, [proposal.environment_id])
    assert second.version == 2
    assert len(second.environments) == 2  # joint mode: env-0 and the proposal

    true_proxy = world.true_weights
    evaluation = plugin_client.evaluate(
        session.session_id, {"w*": true_proxy}, num_posterior_samples=4, num_deploy_tasks=10
    )
    assert evaluation.num_tasks == 10
    by_label = {e.label: e for e in evaluation.evaluations}
    assert by_label["w*"].mean_regret == pytest.approx(0.0, abs=1e-5)
    assert set(by_label["posterior"].violations) == {"collision", "far_from_goal"}

    png = plugin_client.render(proposal.environment_id, {"w*": true_proxy}, session_id=session.session_id)
    assert png[:4] == b"\x89PNG"

    # Deployment on a world without an objective solver of its own: the best of the draws' plans
    # (its value, relative to each draw's best candidate, is at most 0); step-wise objectives need
    # per-step rewards only such a solver sees (docs/deploy.md).
    plan = plugin_client.plan_deployment(session.session_id, "env-0", "worst_case", num_samples=4, seed=1)
    assert plan.solver == "best_of_samples" and plan.value <= 0.0 and plan.num_samples == 4
    with pytest.raises(grpc.RpcError) as refused:
        plugin_client.plan_deployment(session.session_id, "env-0", "worst_case_stepwise")
    assert refused.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert [path for path, _ in field_violations(refused.value)] == ["objective.kind"]


def test_an_unknown_world_is_invalid_argument_and_lists_the_installed_ones(plugin_client, plugin_server):
    with pytest.raises(grpc.RpcError) as error:
        plugin_client.create_session(world="no-such-world")
    assert error.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    details = error.value.details()
    assert "no-such-world" in details
    assert WORLD in details and "lavaland" in details and "highway" in details
    assert plugin_client.wait_until_healthy(timeout=120)
    log = plugin_server.log()
    assert f"planner of world {WORLD} ready" in log and "of world highway" not in log
