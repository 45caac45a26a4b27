"""The highway behaves as before the world contract: plans, posteriors and proposals at fixed seeds
agree with the values pinned from the earlier code (tests/data/make_highway_pins.py).

The pins were written on another machine, so the comparisons allow what float32 and XLA allow
there, no more:

- XLA does not promise the same order of floating-point reductions on every CPU (vector width,
  fused multiply-adds), so a sum can differ in its last bits. One such difference is
  `EPS = 2**-23` relative; the planner's 200 Adam steps feed it back through the dynamics, so
  plans get `ROUNDING = 1024 * EPS` (about 1.2e-4) relative to their scale. Measured with
  `XLA_FLAGS=--xla_cpu_max_isa=SSE4_2` against pins made with AVX-512: 2.4e-5 on feature sums,
  5e-6 absolute on controls.
- Violation counts, the candidate environments (integer draws) and the proposals chosen among them
  are exact: a count flips only if a trajectory lands within ROUNDING of a threshold.
- The particle posteriors contain discontinuous steps (resampling picks an index by comparing a
  cumulative sum with a uniform; Metropolis accepts by comparing two numbers). On most machines the
  run takes the pins' path and agrees to ROUNDING; when one last-bit difference flips one such
  decision, the run follows another random path and agrees only statistically: each feature's
  posterior mean within `MONTE_CARLO_SE` standard errors of the pin, the standard error taken as
  sd / sqrt(particles / 10) (10 copies per independent draw, a conservative allowance for the
  duplicates resampling makes). Seen with SSE4_2: SIR keeps the path (1e-7 relative), SMC leaves it
  (means 1.2 standard errors away).
`make test-cpu-variants` runs this file (and the other cross-process and cross-language
comparisons) under SSE4_2 and on one core.
"""

import json
import logging
import os

import numpy as np
import pytest

from tests.data.make_highway_pins import PARTICLES, pins

PINS = os.path.join(os.path.dirname(__file__), "data", "highway_pins.json")
EPS = float(np.finfo(np.float32).eps)  # 2**-23: one rounding of a float32
ROUNDING = 1024 * EPS  # relative allowance for a value computed through the planner
MONTE_CARLO_SE = 5.0  # standard errors allowed between posterior means on different random paths

log = logging.getLogger(__name__)


@pytest.fixture(scope="module")
def pinned():
    with open(PINS) as handle:
        return json.load(handle)


@pytest.fixture(scope="module")
def now():
    return pins()


def assert_close_to_rounding(after, before, what):
    """`after` equals `before` up to ROUNDING relative to the largest magnitude of `before`."""
    after, before = np.asarray(after, np.float64), np.asarray(before, np.float64)
    scale = max(float(np.abs(before).max()), EPS)
    np.testing.assert_allclose(after, before, rtol=ROUNDING, atol=ROUNDING * scale, err_msg=what)


@pytest.mark.parametrize("planner", ["paper", "default"])
def test_plans_are_unchanged(pinned, now, planner):
    before, after = pinned[f"plan_{planner}"], now[f"plan_{planner}"]
    for name in ("features", "controls"):
        assert_close_to_rounding(after[name], before[name], name)
    assert after["violations"] == before["violations"]


def same_path(after, before):
    """Whether this run's posterior took the pins' path (agrees to rounding)."""
    scale = np.abs(np.asarray(before["posterior_sd"]))
    difference = np.abs(np.asarray(after["posterior_mean"]) - np.asarray(before["posterior_mean"]))
    return bool(np.all(difference <= ROUNDING * scale))


@pytest.mark.parametrize("backend", ["sir", "smc"])
def test_posteriors_and_proposals_are_unchanged(pinned, now, backend):
    before, after = pinned[f"session_{backend}"], now[f"session_{backend}"]
    # The simulated designer's proxies are prior samples picked through the normalisers' plans.
    assert_close_to_rounding(after["proxies"], before["proxies"], "proxies")
    if same_path(after, before):
        for name in ("posterior_mean", "posterior_sd", "proposal_scores", "proposal_standard_errors"):
            assert_close_to_rounding(after[name], before[name], name)
        np.testing.assert_array_equal(after["proposal_tasks"], before["proposal_tasks"])
        return
    log.warning("%s left the pinned random path (a rounding flipped a discrete step): comparing statistically", backend)
    mean_before, sd_before = np.asarray(before["posterior_mean"]), np.asarray(before["posterior_sd"])
    standard_error = sd_before / np.sqrt(PARTICLES[backend] / 10)
    distance = np.abs(np.asarray(after["posterior_mean"]) - mean_before) / standard_error
    assert np.all(distance <= MONTE_CARLO_SE), f"posterior means {distance.round(2)} standard errors from the pins"
    np.testing.assert_allclose(after["posterior_sd"], sd_before, rtol=0.25)
    assert len(after["proposal_tasks"]) == len(before["proposal_tasks"])
