"""The highway behaves exactly as before the world contract: plans, posteriors and proposals at
fixed seeds equal the values pinned from the earlier code (tests/data/make_highway_pins.py)."""

import json
import os

import numpy as np
import pytest

from tests.data.make_highway_pins import pins

PINS = os.path.join(os.path.dirname(__file__), "data", "highway_pins.json")


@pytest.fixture(scope="module")
def pinned():
    with open(PINS) as handle:
        return json.load(handle)


@pytest.fixture(scope="module")
def now():
    return pins()


@pytest.mark.parametrize("planner", ["paper", "default"])
def test_plans_are_unchanged(pinned, now, planner):
    before, after = pinned[f"plan_{planner}"], now[f"plan_{planner}"]
    np.testing.assert_array_equal(np.array(after["features"], np.float32), np.array(before["features"], np.float32))
    np.testing.assert_array_equal(np.array(after["controls"], np.float32), np.array(before["controls"], np.float32))
    assert after["violations"] == before["violations"]


@pytest.mark.parametrize("backend", ["sir", "smc"])
def test_posteriors_and_proposals_are_unchanged(pinned, now, backend):
    before, after = pinned[f"session_{backend}"], now[f"session_{backend}"]
    for name in ("proxies", "posterior_mean", "posterior_sd", "proposal_tasks", "proposal_scores"):
        np.testing.assert_array_equal(np.array(after[name]), np.array(before[name]), err_msg=name)
