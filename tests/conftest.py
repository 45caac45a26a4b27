"""Shared fixtures: one world and one planner preset per session, so jitted code is compiled once."""

import jax
import numpy as np
import pytest

from ard_pp.env.highway import HighwayWorld

jax.config.update("jax_platforms", "cpu")


@pytest.fixture(scope="session")
def world() -> HighwayWorld:
    return HighwayWorld()


@pytest.fixture(scope="session")
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture(scope="session")
def fast_planner():
    """A cheap planner for tests of what sits on top of planning (compiled once per session)."""
    import dataclasses

    from ard_pp.plan import PAPER

    return dataclasses.replace(PAPER, num_steps=20, chunk_sizes=(1, 16, 64), name="test-fast")
