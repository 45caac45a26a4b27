"""The design loop end to end with tiny sizes: it improves regret, is reproducible, and a failed
step leaves the session as it was."""

import dataclasses

import jax
import numpy as np
import pytest

from ard_pp import design
from ard_pp.acquire import AcquisitionConfig
from ard_pp.env.highway import INITIAL_TASKS, PAPER, HighwayWorld
from ard_pp.evaluate import build_deploy_reference, evaluate_weights
from ard_pp.infer import SIRConfig
from ard_pp.model import ModelConfig, sample_prior


@pytest.fixture(scope="module")
def config():
    # The paper planner: with a weaker one every reward plans alike and regret says little.
    return design.DesignConfig(
        world=HighwayWorld(),
        model=ModelConfig(num_normalisers=300, mode="joint"),
        planner=PAPER,
        inference=SIRConfig(num_particles=2000, rejuvenation_steps=5),
        acquisition=AcquisitionConfig(num_candidates=8, num_particles=24),
    )


@pytest.fixture(scope="module")
def reference():
    return build_deploy_reference(HighwayWorld(), PAPER, num_tasks=40)


@pytest.fixture(scope="module")
def loop(config, reference):
    """Start on T1, then three rounds of max-info proposals answered by the simulated designer."""
    session = design.simulated_update(design.start_session(config, seed=3), INITIAL_TASKS[:1])
    for _ in range(3):
        proposal = design.propose(session, "max_info")
        session = design.simulated_update(session, proposal.tasks[:1])
    return session, None


def test_a_short_loop_improves_regret_over_the_prior(loop, config, reference):
    """Four observations make the belief's draws plan better than the prior's (the regret after one
    observation is often already low, so the prior is the baseline that cannot be lucky)."""
    session, _ = loop
    assert session.version == 4 and session.posterior.num_observations == 4
    prior = np.exp(np.asarray(sample_prior(jax.random.key(0), 32, 6, config.model)))
    prior_regret = evaluate_weights(prior, reference, config.world, config.planner).mean_regret
    posterior_regret = design.evaluate(session, reference, num_samples=32)["posterior"].mean_regret
    assert posterior_regret < 0.8 * prior_regret, (posterior_regret, prior_regret)


def test_joint_mode_accumulates_environments(loop):
    session, _ = loop
    sizes = [len(record.tasks) for record in session.history]
    assert sizes == [1, 2, 3, 4]


def test_a_rebuilt_session_proposes_the_same(loop, config):
    session, _ = loop
    rebuilt = design.start_session(config, seed=3)
    for record in session.history:
        rebuilt = design.update(rebuilt, record.proxy, record.tasks[-1:])
    np.testing.assert_allclose(rebuilt.posterior.mean(), session.posterior.mean(), rtol=1e-5)
    np.testing.assert_array_equal(design.propose(rebuilt).tasks, design.propose(session).tasks)


def test_a_failed_update_leaves_the_session_intact(loop):
    session, _ = loop
    before = session.posterior
    with pytest.raises(ValueError, match="must be positive"):
        design.update(session, -np.ones(6), INITIAL_TASKS[:1])
    with pytest.raises(ValueError, match="environment set is empty"):
        design.update(session, np.ones(6), np.zeros((0, 6)))
    assert session.posterior is before and session.version == 4


def test_proposal_before_any_observation_is_refused(config):
    with pytest.raises(ValueError, match="at least one observation"):
        design.propose(design.start_session(config), "max_info")
    # Random needs no posterior.
    assert design.propose(design.start_session(config), "random").tasks.shape == (1, 6)


def test_a_session_has_one_world(config):
    fresh = design.add_feature(design.start_session(config, seed=3), "bias")  # before any observation
    assert fresh.config.world is fresh.evidence.world is fresh.world
    assert fresh.world.features == config.world.features + ("bias",)
    session = design.start_session(config, seed=3)
    other = dataclasses.replace(config, world=config.world.with_feature("bias"))
    with pytest.raises(ValueError, match="one world per session"):
        dataclasses.replace(session, config=other)


def test_an_update_and_a_proposal_report_their_progress_through_logging(caplog):
    """The long parts of a session (the normalisers' planning, the proposal's scoring) say what they
    plan and how long it took on the ard_pp loggers at INFO; nothing is printed."""
    import logging
    import re

    from ard_pp.env.lavaland import LavalandWorld

    world = LavalandWorld()
    # The service tests' session sizes (launcher.SMALL_SESSION): their servers' Lavaland loops
    # compile the same programs, which a run's compilation cache then shares.
    config = design.DesignConfig(
        world=world,
        model=ModelConfig(num_normalisers=60),
        inference=SIRConfig(num_particles=400, rejuvenation_steps=2),
        acquisition=AcquisitionConfig(num_candidates=4, num_particles=8),
    )
    caplog.set_level(logging.INFO, logger="ard_pp")
    session = design.update(design.start_session(config, seed=0), np.ones(4, np.float32), world.initial_tasks()[:1])
    design.propose(session, "max_info")
    lines = {(r.name, r.getMessage()) for r in caplog.records}
    assert ("ard_pp.evidence", "planning the 60 normalisers on 1 new environment(s) of lavaland: 60 plans") in lines
    assert any(
        name == "ard_pp.evidence" and re.fullmatch(r"normalisers planned on 1 environment\(s\) in \d+\.\d s", m)
        for name, m in lines
    )
    scoring = [m for name, m in lines if name == "ard_pp.acquire"]
    assert any(
        re.fullmatch(
            r"scoring 4 candidate environments by max_info with 8 posterior particles \(\d+ distinct\): \d+ plans", m
        )
        for m in scoring
    ), scoring
    assert any(re.fullmatch(r"scored 4 candidates by max_info in \d+\.\d s: best .+ ± .+", m) for m in scoring), scoring
    # ... and the planning underneath reports its own lines: the normalisers' 60 pairs among them.
    assert any(name == "ard_pp.plan" and m.startswith("planning 60 pairs on lavaland in ") for name, m in lines)
