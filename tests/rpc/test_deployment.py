"""PlanDeployment and ExportRewardCard over a real channel (docs/service.md, docs/deploy.md,
docs/reward-card.md): the plans are the library's, every bad field is named, the card carries the
session's posterior, evidence and proposals, and loads back with its samples. Small Lavaland
sessions on the shared server."""

import hashlib
import json
import math
import os
import subprocess
import sys

import arviz as az
import grpc
import numpy as np
import pytest

from ard_pp.deploy import MAX_SAMPLES, DeployObjective, plan_deployment
from ard_pp.env.lavaland import LavalandWorld
from ard_pp.errors import InvalidInputError
from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.client import ArdClient, field_violations, load_reward_card
from ard_pp_service.errors import MAX_MESSAGE
from ard_pp_service.launcher import SMALL_SESSION
from ard_pp_service.reward_card import RewardCard, schema_text

from .server_helpers import ROOT

TRUE = {"target": 1.0, "dirt": 0.1, "grass": 0.4, "lava": 4.0}
LAVA_BLIND = {**TRUE, "lava": 0.01}
LAVALAND = {**SMALL_SESSION, "world": "lavaland", "mode": "joint"}
SAFETY_NET = "unvalidated ValueError"


class Designed:
    """A Lavaland session with two proxies and one proposal, and one with no update yet."""

    def __init__(self, client: ArdClient) -> None:
        self.client, self.stub = client, client.stub
        created = client.create_session(**LAVALAND)
        self.sid = created.session_id
        self.map = list(created.environments[0].environment.task)
        client.update_belief(self.sid, LAVA_BLIND, ["env-0"])
        self.proposal = client.propose_environment(self.sid, acquisition="random", top_k=2)
        self.last = client.update_belief(self.sid, TRUE, [self.proposal.proposals[0].environment_id])
        self.fresh = client.create_session(**LAVALAND).session_id

    def deploy(self, objective=None, session_id=None, environment="env-0", **fields):
        if isinstance(environment, str):
            environment = pb.EnvironmentRef(environment_id=environment)
        elif environment is not None:
            environment = pb.EnvironmentRef(environment=pb.Environment(task=environment))
        request = pb.PlanDeploymentRequest(
            session_id=self.sid if session_id is None else session_id,
            environment=environment,
            objective=objective,
            **fields,
        )
        return self.stub.PlanDeployment(request)

    def draws(self, num_samples, seed):
        """The session's S posterior draws of that seed, as PlanTrajectories plans them (F float32)."""
        planned = self.client.plan_trajectories(self.sid, "env-0", num_posterior_samples=num_samples, seed=seed)
        return np.array([[t.weights[f] for f in TRUE] for t in planned.trajectories], np.float32)


@pytest.fixture(scope="module")
def designed(server):
    with ArdClient(server.address) as client:
        yield Designed(client)


def objective(kind="mean", **fields):
    return pb.DeployObjective(kind=getattr(pb, f"DEPLOY_OBJECTIVE_KIND_{kind.upper()}"), **fields)


@pytest.mark.parametrize(
    "kind, fields",
    [
        ("worst_case", {}),
        ("broil", {"broil_lambda": 0.0, "cvar_alpha": 0.25}),
        ("soft_worst_case", {"temperature": 0.5}),
        ("worst_case_stepwise", {}),
    ],
)
def test_the_plan_is_the_librarys_on_the_sessions_draws(designed, kind, fields):
    reply = designed.deploy(objective(kind, **fields), num_samples=16, seed=3)
    world = LavalandWorld()
    library = plan_deployment(world, DeployObjective(kind, **fields), designed.draws(16, 3), designed.map)
    assert (reply.solver, reply.num_samples, reply.version) == ("exact", 16, 2)
    assert reply.value == library.value
    assert [reply.features[f] for f in TRUE] == library.features.tolist()
    assert reply.violations == {name: float(count) for name, count in library.violations.items()}
    assert np.array(reply.controls).reshape(world.horizon, reply.control_dim).tolist() == library.controls.tolist()
    states = np.array(reply.states).reshape(world.horizon + 1, reply.state_dim)
    assert states.tolist() == np.asarray(library.states, np.float64).tolist()
    assert len(reply.positions) == (world.horizon + 1) * 2  # Lavaland has a scene


def test_defaults_are_filled_in_and_map_plans_one_draw(designed):
    reply = designed.deploy()
    echoed = reply.objective
    assert (echoed.kind, echoed.baseline) == (pb.DEPLOY_OBJECTIVE_KIND_MEAN, pb.DEPLOY_BASELINE_OPTIMUM)
    assert (echoed.temperature, echoed.broil_lambda, echoed.cvar_alpha) == (1.0, 0.5, pytest.approx(0.1))
    assert reply.num_samples == 32 and reply.compute_ms > 0
    # Without a seed, Evaluate's (and PlanTrajectories') draws at this version.
    samples = designed.draws(32, None)
    assert reply.value == plan_deployment(LavalandWorld(), DeployObjective("mean"), samples, designed.map).value
    # MAP: the mean objective over one of the draws (the one of largest log posterior).
    map_reply = designed.deploy(objective("map"), num_samples=8, seed=5)
    draws = designed.draws(8, 5)
    one_draw = [
        plan_deployment(LavalandWorld(), DeployObjective("mean"), draws[s : s + 1], designed.map) for s in range(8)
    ]
    assert any(
        p.value == map_reply.value and p.features.tolist() == [map_reply.features[f] for f in TRUE] for p in one_draw
    )


# (name, request fields, the BadRequest field path, a phrase of the reason)
CASES = [
    ("lambda above 1", {"objective": objective("broil", broil_lambda=1.5)}, "objective.broil_lambda", "[0, 1]"),
    ("lambda below 0", {"objective": objective("broil", broil_lambda=-0.1)}, "objective.broil_lambda", "[0, 1]"),
    ("lambda nan", {"objective": objective("broil", broil_lambda=math.nan)}, "objective.broil_lambda", "[0, 1]"),
    ("alpha 0", {"objective": objective("broil", cvar_alpha=0.0)}, "objective.cvar_alpha", "(0, 1)"),
    ("alpha 1", {"objective": objective("broil", cvar_alpha=1.0)}, "objective.cvar_alpha", "(0, 1)"),
    (
        "temperature 0",
        {"objective": objective("soft_worst_case", temperature=0.0)},
        "objective.temperature",
        "positive",
    ),
    ("temperature -1", {"objective": objective(temperature=-1.0)}, "objective.temperature", "positive"),
    ("temperature inf", {"objective": objective(temperature=math.inf)}, "objective.temperature", "finite"),
    ("kind 99", {"objective": pb.DeployObjective(kind=99)}, "objective.kind", "unknown deployment objective kind"),
    ("baseline 99", {"objective": pb.DeployObjective(baseline=99)}, "objective.baseline", "unknown baseline enum"),
    ("scale 99", {"objective": pb.DeployObjective(scale=99)}, "objective.scale", "unknown scale enum"),
    ("S above the cap", {"num_samples": MAX_SAMPLES + 1}, "num_samples", f"less than or equal to {MAX_SAMPLES}"),
    ("S negative", {"num_samples": -1}, "num_samples", "greater than or equal to 1"),
    ("no environment", {"environment": None}, "environment", "an environment is required"),
    ("unknown environment id", {"environment": "env-99"}, "environment.environment_id", "unknown environment id"),
    ("environment too short", {"environment": [0.0] * 6}, "environment.environment.task", "102 finite numbers"),
    ("environment not finite", {"environment": [math.nan] * 102}, "environment.environment.task", "non-finite"),
    ("long session id", {"session_id": "q" * 200}, "session_id", "1 to 128 characters"),
]


@pytest.mark.parametrize("fields, field, reason", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_every_bad_field_is_named(designed, server, fields, field, reason):
    log_before = len(server.log())
    with pytest.raises(grpc.RpcError) as raised:
        designed.deploy(**fields)
    error = raised.value
    assert error.code() == grpc.StatusCode.INVALID_ARGUMENT, error.details()
    assert [path for path, _ in field_violations(error)] == [field]
    assert reason in error.details() and len(error.details()) <= MAX_MESSAGE
    assert SAFETY_NET not in server.log()[log_before:]


def test_a_session_without_posterior_is_a_failed_precondition(designed):
    for call in (
        lambda: designed.deploy(session_id=designed.fresh),
        lambda: designed.client.export_reward_card(designed.fresh, "unused"),
    ):
        with pytest.raises(grpc.RpcError) as raised:
            call()
        assert raised.value.code() == grpc.StatusCode.FAILED_PRECONDITION, raised.value.details()
    with pytest.raises(grpc.RpcError) as raised:
        designed.client.export_reward_card("no-such-session", "unused")
    assert raised.value.code() == grpc.StatusCode.NOT_FOUND


def test_the_reward_card_carries_the_sessions_posterior(designed, tmp_path):
    card = designed.client.export_reward_card(designed.sid, tmp_path)
    loaded = load_reward_card(tmp_path / "reward_card.json")
    assert loaded == card and loaded.session_id == designed.sid and loaded.session_version == 2
    assert (loaded.world.name, loaded.features, loaded.world.horizon) == ("lavaland", list(TRUE), 20)
    assert loaded.world.version is not None and loaded.world.version.startswith("ard-pp ")

    # The weights against GetPosterior's draws: E[w], and the 90 % interval of the UpdateBelief summary.
    posterior = designed.client.get_posterior(designed.sid)
    shape = (posterior.num_chains, posterior.num_draws, len(TRUE))
    log_weights = np.array(posterior.log_weights).reshape(shape).reshape(-1, len(TRUE))
    log_p = np.array(posterior.log_particle_weights).ravel()
    p = np.exp(log_p - np.logaddexp.reduce(log_p))
    summary = {row.feature: row for row in designed.last.summary.features}
    for i, row in enumerate(loaded.weights):
        assert row.mean == pytest.approx(float(p @ np.exp(log_weights[:, i])), rel=1e-9)
        assert row.interval_low == pytest.approx(math.exp(summary[row.feature].interval_low), rel=1e-12)
        assert row.interval_high == pytest.approx(math.exp(summary[row.feature].interval_high), rel=1e-12)
        inside = p[(np.exp(log_weights[:, i]) >= row.interval_low) & (np.exp(log_weights[:, i]) <= row.interval_high)]
        assert 0.8 <= inside.sum() <= 1.0  # a 90 % interval of a 400-particle set
        assert row.log_mean == pytest.approx(summary[row.feature].mean, rel=1e-12)
    # MAP: one of the draws, with a finite log posterior.
    map_vector = np.log(loaded.weight_vector("map"))
    assert np.min(np.abs(log_weights - map_vector).max(axis=1)) < 1e-6
    assert math.isfinite(loaded.posterior.map_log_posterior)
    assert loaded.weights_by_name("mean") == {row.feature: row.mean for row in loaded.weights}

    # The evidence, the proposal and the settings of the session.
    session = designed.client.get_session(designed.sid)
    assert [(u.version, u.proxy, u.environment_ids) for u in loaded.evidence.proxies] == [
        (u.version, dict(u.proxy), list(u.environment_ids)) for u in session.updates
    ]
    known = {e.environment_id: list(e.environment.task) for e in session.environments}
    assert {e.environment_id: e.task for e in loaded.evidence.environments} == {
        i: known[i] for u in session.updates for i in u.environment_ids
    }
    [acquisition] = loaded.acquisitions
    assert (acquisition.version, acquisition.acquisition) == (1, "random")
    assert acquisition.environment_ids == [p.environment_id for p in designed.proposal.proposals]
    assert acquisition.scores == pytest.approx([p.score for p in designed.proposal.proposals])
    assert loaded.settings["world"] == "lavaland" and loaded.settings["num_particles"] == 400
    assert {"python", "ard-pp", "jax", "blackjax", "arviz"} <= set(loaded.versions)

    # The samples: the file the card names, checksummed, holding the session's draws.
    netcdf = (tmp_path / loaded.posterior.samples.file).read_bytes()
    assert hashlib.sha256(netcdf).hexdigest() == loaded.posterior.samples.sha256
    assert len(netcdf) == loaded.posterior.samples.num_bytes
    tree = loaded.load_samples()
    draws = tree["posterior"]["reward_weight"]
    assert list(draws["feature"].values) == list(TRUE) and draws.sizes["chain"] == 1
    # The draws GetPosterior's netCDF holds (the same export), each one a particle of the session.
    (tmp_path / "get_posterior.nc").write_bytes(designed.client.get_posterior(designed.sid, True).netcdf)
    served = az.from_netcdf(str(tmp_path / "get_posterior.nc"))["posterior"]["log_reward_weight"].values
    assert np.array_equal(tree["posterior"]["log_reward_weight"].values, served)
    gaps = np.abs(served.reshape(-1, 1, 4) - log_weights[None]).max(axis=2).min(axis=1)
    assert gaps.max() < 1e-6
    tampered = bytearray(netcdf)
    tampered[-1] ^= 1
    (tmp_path / loaded.posterior.samples.file).write_bytes(bytes(tampered))
    with pytest.raises(InvalidInputError, match="not its samples"):
        loaded.load_samples()


def test_the_committed_json_schema_is_current_and_cards_follow_it(designed, tmp_path):
    with open(os.path.join(ROOT, "docs", "reward-card.schema.json")) as handle:
        regenerate = "regenerate: python -m ard_pp_service.reward_card > docs/reward-card.schema.json"
        assert handle.read() == schema_text(), regenerate
    jsonschema = pytest.importorskip("jsonschema")
    card = designed.client.export_reward_card(designed.sid, tmp_path)
    jsonschema.validate(json.loads(card.to_json()), json.loads(schema_text()))
    with pytest.raises(ValueError):
        RewardCard.model_validate_json(card.to_json().replace('"schema_version": 1', '"schema_version": 2'))


def test_ard_export_writes_a_card(designed, server, tmp_path):
    out = tmp_path / "card"
    result = subprocess.run(
        [sys.executable, "-m", "ard_pp.cli", "export", designed.sid, "--target", server.address, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    card = RewardCard.load(out / "reward_card.json")
    assert card.session_id == designed.sid and "lava" in result.stdout
    assert card.load_samples()["posterior"]["reward_weight"].sizes["feature"] == 4

    from ard_pp_service.export_cli import main

    assert main(["no-such-session", "--target", server.address, "--out", str(tmp_path / "none")]) == 1


def test_the_designer_baseline_is_what_the_sessions_proxies_were_approved_on(designed):
    """φ̄₀ = the mean feature sums of each update's proxy planned on the environments it counted
    for: the server takes it from the session's evidence, the test plans it here."""
    from ard_pp.plan import plan_trajectories

    world = LavalandWorld()
    session = designed.client.get_session(designed.sid)
    tasks = {known.environment_id: list(known.environment.task) for known in session.environments}
    pairs = [(update.proxy, tasks[env]) for update in session.updates for env in update.environment_ids]
    proxies = np.array([[proxy[f] for f in TRUE] for proxy, _ in pairs], np.float32)
    approved = plan_trajectories(proxies, np.array([t for _, t in pairs], np.float32), None, world)
    phi0 = np.asarray(approved.features, np.float64).mean(axis=0)
    kind = objective("worst_case", baseline=pb.DEPLOY_BASELINE_DESIGNER)
    reply = designed.deploy(kind, num_samples=16, seed=3)
    library = plan_deployment(
        world, DeployObjective("worst_case", "designer"), designed.draws(16, 3), designed.map, baseline_features=phi0
    )
    assert reply.objective.baseline == pb.DEPLOY_BASELINE_DESIGNER and reply.solver == "exact"
    assert reply.value == pytest.approx(library.value, rel=1e-12)
    assert [reply.features[f] for f in TRUE] == library.features.tolist()
    assert reply.objective.scale == pb.DEPLOY_SCALE_NONE  # the default, filled in
    # The designer scale takes the same φ̄₀, whatever the baseline.
    for baseline in (pb.DEPLOY_BASELINE_DESIGNER, pb.DEPLOY_BASELINE_OPTIMUM):
        kind = objective("worst_case_stepwise", baseline=baseline, scale=pb.DEPLOY_SCALE_DESIGNER)
        reply = designed.deploy(kind, num_samples=16, seed=3)
        library_baseline = "designer" if baseline == pb.DEPLOY_BASELINE_DESIGNER else "optimum"
        scaled = DeployObjective("worst_case_stepwise", library_baseline, scale="designer")
        library = plan_deployment(world, scaled, designed.draws(16, 3), designed.map, baseline_features=phi0)
        assert reply.objective.scale == pb.DEPLOY_SCALE_DESIGNER and reply.solver == "exact"
        assert reply.value == pytest.approx(library.value, rel=1e-12)
        assert [reply.features[f] for f in TRUE] == library.features.tolist()
    # The Python client asks for it by name.
    named = designed.client.plan_deployment(
        designed.sid, "env-0", kind="worst_case_stepwise", baseline="optimum", scale="designer", num_samples=16, seed=3
    )
    assert named.objective.scale == pb.DEPLOY_SCALE_DESIGNER and named.value == reply.value
