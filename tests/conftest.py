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
