"""The stack on every built-in world: the design loop with every acquisition, evaluation,
diagnostics, feature augmentation and the experiment runner (tiny sizes), plus the refusals that
depend on what a world offers."""

import dataclasses

import jax
import numpy as np
import pytest

from ard_pp import design, diagnostics
from ard_pp.acquire import AcquisitionConfig
from ard_pp.env import make_world, true_weight_vector
from ard_pp.evaluate import build_deploy_reference, evaluate_weights
from ard_pp.experiment import PRESETS_BY_NAME, RunSpec, run_experiment
from ard_pp.infer import NUTSConfig, RWMConfig, SIRConfig, SMCConfig
from ard_pp.model import ModelConfig

WORLDS = ["highway", "lavaland"]
# The sizes of the experiment runner's "tiny" preset (100 normalisers, SIR with 500 particles and 2
# moves, 4 candidates scored with 16 particles, 4 draws evaluated on 12 deploy environments), so the
# runner's test below reuses the programs the loop compiled.
TINY = PRESETS_BY_NAME["tiny"]
BACKENDS = {
    "sir": SIRConfig(num_particles=TINY.num_sir_particles, rejuvenation_steps=TINY.rejuvenation_steps),
    "smc": SMCConfig(num_particles=500),
    "mcmc": NUTSConfig(num_chains=2, num_warmup=100, num_draws=100, min_ess=0.0),  # plumbing: fixed length
    "rwm": RWMConfig(num_draws=2000),
}


@pytest.fixture(scope="module", params=WORLDS)
def world(request):
    return make_world(request.param)


@pytest.fixture(scope="module")
def planner(world, fast_planner):
    # The highway's full planner is slow to compile; its cheap test preset plans the same way.
    return fast_planner if world.name == "highway" else world.default_planner


def config_for(world, planner, backend="sir", mode="joint"):
    return design.DesignConfig(
        world=world,
        model=ModelConfig(num_normalisers=TINY.num_normalisers, mode=mode),
        planner=planner,
        inference=BACKENDS[backend],
        acquisition=AcquisitionConfig(
            num_candidates=TINY.num_candidates, num_particles=TINY.num_particles, num_difficult=50
        ),
    )


@pytest.fixture(scope="module")
def session(world, planner):
    session = design.start_session(config_for(world, planner), seed=1)
    for task in world.initial_tasks():
        session = design.simulated_update(session, task[None])
    return session


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_every_backend_runs_the_loop(world, planner, backend):
    session = design.start_session(config_for(world, planner, backend, mode="independent"), seed=2)
    session = design.simulated_update(session, world.initial_tasks()[:1])
    proposal = design.propose(session, "max_info", top_k=2)
    session = design.simulated_update(session, proposal.tasks[:1])
    assert session.version == 2 and session.posterior.features == world.features
    assert np.all(np.isfinite(session.posterior.mean()))


@pytest.mark.parametrize("acquisition", ["max_info", "random", "difficult", "violations"])
def test_every_acquisition_proposes_valid_environments(session, acquisition):
    proposal = design.propose(session, acquisition, top_k=2)
    assert proposal.tasks.shape == (2, session.world.task_dim)
    session.world.check_tasks(proposal.tasks)
    assert np.all(np.diff(proposal.candidate_scores[np.argsort(-proposal.candidate_scores)]) <= 0)


def test_evaluation_and_diagnostics(session, world, planner):
    reference = build_deploy_reference(world, planner, num_tasks=TINY.num_deploy_tasks)
    report = design.evaluate(session, reference, num_samples=TINY.num_eval_samples)
    assert 0 <= report["posterior"].mean_regret <= 1.0 + 1e-6
    assert set(report["proxy"].violations) == set(world.violation_names)
    # w* itself has no regret (exactly so where planning is exact).
    true = evaluate_weights(true_weight_vector(world)[None], reference, world, planner)
    assert abs(true.mean_regret) < 1e-6
    table = diagnostics.summary(session.posterior)
    assert list(table.index) == list(world.features)
    assert diagnostics.to_datatree(session.posterior) is not None


def test_adding_a_feature(session):
    extra = session.world.extra_features[0]
    grown = design.add_feature(session, extra)
    assert grown.world.features == session.world.features + (extra,)
    # One source of truth: the config names the very world the evidence plans on.
    assert grown.config.world is grown.evidence.world is grown.world
    assert grown.posterior.features[-1] == extra
    num_features = len(grown.world.features)
    assert grown.posterior.log_reward_weights.shape[-1] == num_features
    assert grown.evidence.normaliser_log_weights.shape == (
        TINY.num_normalisers,
        num_features,
    )  # redrawn in F + 1 dimensions
    assert grown.evidence.num_observations == session.evidence.num_observations
    assert design.propose(grown).tasks.shape == (1, session.world.task_dim)
    # The old proxies' trajectories are re-scored, not re-planned: their old features are unchanged.
    for before, after in zip(session.evidence.observations, grown.evidence.observations):
        np.testing.assert_allclose(after.proxy_features[:, :-1], before.proxy_features, rtol=1e-5, atol=1e-5)


def test_the_experiment_runner(world, tmp_path):
    preset = dataclasses.replace(TINY, num_iterations=1)
    if world.name == "highway":  # the cheap preset the loop above planned with, not the default planner
        preset = dataclasses.replace(preset, planner="quick")
    path = str(tmp_path / "runs.json")
    record = run_experiment([RunSpec(0, "max_info", "joint")], preset, path, log=lambda m: None, world=world)
    run = record.runs["joint/max_info/seed0"]
    assert run["complete"] and record.world == world.name
    row = run["iterations"][0]
    assert len(row["proxy"]) == len(world.features) and len(row["posterior_sd_log_weights"]) == len(world.features)
    other = "lavaland" if world.name == "highway" else "highway"
    with pytest.raises(ValueError, match="world"):
        run_experiment([RunSpec(0, "max_info", "joint")], preset, path, log=lambda m: None, world=make_world(other))


def test_a_world_without_difficulty_refuses_the_difficult_baseline(session):
    @dataclasses.dataclass(frozen=True)
    class Plain:
        inner: object

        def __getattr__(self, name):
            if name == "difficulty":
                raise AttributeError(name)
            return getattr(self.inner, name)

    from ard_pp.acquire import propose

    world = Plain(session.world)
    with pytest.raises(ValueError, match="no difficulty score"):
        propose(
            jax.random.key(0),
            "difficult",
            session.posterior,
            world,
            session.config.planner,
            session.config.model,
            session.world.devel_tasks()[:100],
        )
