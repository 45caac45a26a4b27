"""Acquisition: max-info on a toy with one separating candidate, standard errors, the baselines,
and bad requests."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ard_pp import acquire
from ard_pp.env.highway import TRUE_WEIGHTS, HighwayWorld, difficulty
from ard_pp.infer import Posterior
from ard_pp.model import ModelConfig

MODEL = ModelConfig()


def two_hypotheses(num: int = 100):
    """Half the particles believe w ∝ (3, 0.1), half w ∝ (0.1, 3): two hypotheses."""
    theta = np.zeros((num, 2), np.float32)
    theta[: num // 2] = np.log([3.0, 0.1])
    theta[num // 2 :] = np.log([0.1, 3.0])
    theta += np.random.default_rng(0).normal(scale=0.01, size=theta.shape).astype(np.float32)
    return theta


def toy_features(theta: np.ndarray, num_candidates: int = 4) -> np.ndarray:
    """Candidate 2 separates the hypotheses (each plan follows its own feature); on the others every
    particle's plan has the same feature sums, so a proxy there says nothing."""
    num = len(theta)
    features = np.ones((num_candidates, num, 2), np.float32)
    first_group = np.arange(num) < num // 2
    features[2, first_group] = [10.0, 0.0]
    features[2, ~first_group] = [0.0, 10.0]
    return features


@pytest.mark.parametrize("kind", ["histogram", "weights"])
def test_max_info_picks_the_separating_candidate(kind):
    theta = two_hypotheses()
    features = toy_features(theta)
    bins = acquire.histogram_bins(theta, MODEL, 200)
    scores, errors = acquire.information_gain(
        jnp.asarray(theta),
        jnp.full(len(theta), -np.log(len(theta))),
        jnp.asarray(features),
        1.0,
        jnp.asarray(bins),
        kind,
    )
    scores = np.asarray(scores)
    assert int(np.argmax(scores)) == 2
    np.testing.assert_allclose(scores[[0, 1, 3]], 0.0, atol=1e-5)  # identical plans carry no information
    if kind == "weights":
        # The separating proxy leaves one hypothesis: the gain approaches log 2.
        assert scores[2] == pytest.approx(np.log(2), abs=0.05)
    assert np.all(np.asarray(errors) >= 0)


def test_standard_error_shrinks_with_more_particles():
    rng = np.random.default_rng(1)

    def error(num):
        theta = rng.normal(size=(num, 2)).astype(np.float32)
        features = rng.normal(scale=5.0, size=(1, num, 2)).astype(np.float32)
        bins = acquire.histogram_bins(theta, MODEL, 200)
        _, errors = acquire.information_gain(
            jnp.asarray(theta), jnp.full(num, -np.log(num)), jnp.asarray(features), 1.0, jnp.asarray(bins), "weights"
        )
        return float(errors[0])

    small, large = np.mean([error(50) for _ in range(5)]), np.mean([error(800) for _ in range(5)])
    assert large < small / 2, (small, large)


@pytest.fixture(scope="module")
def posterior():
    theta = np.log(TRUE_WEIGHTS) + np.random.default_rng(2).normal(scale=0.5, size=(1, 40, 6)).astype(np.float32)
    return Posterior(theta, np.full((1, 40), -np.log(40)), "sir", HighwayWorld().features, 1, {})


@pytest.fixture(scope="module")
def candidate_set():
    return HighwayWorld().devel_tasks()[::1000]


def test_max_info_on_the_highway_plans_particles_on_candidates(posterior, candidate_set, fast_planner):
    config = acquire.AcquisitionConfig(num_candidates=6, num_particles=16)
    proposal = acquire.propose(
        jax.random.key(0), "max_info", posterior, HighwayWorld(), fast_planner, MODEL, candidate_set, config, top_k=3
    )
    assert proposal.tasks.shape == (3, 6) and proposal.candidate_tasks.shape == (6, 6)
    assert np.all(np.diff(proposal.scores) <= 0)  # best first
    assert np.all(np.isfinite(proposal.candidate_scores)) and np.all(proposal.candidate_standard_errors >= 0)
    assert all(any(np.array_equal(t, p) for p in candidate_set) for t in proposal.candidate_tasks)
    again = acquire.propose(
        jax.random.key(0), "max_info", posterior, HighwayWorld(), fast_planner, MODEL, candidate_set, config, top_k=3
    )
    np.testing.assert_array_equal(again.tasks, proposal.tasks)  # seeded: reproducible


def test_baselines(posterior, candidate_set, fast_planner):
    world = HighwayWorld()
    config = acquire.AcquisitionConfig(num_candidates=8, num_particles=8, num_difficult=20)
    random = acquire.propose(
        jax.random.key(1), "random", None, world, fast_planner, MODEL, candidate_set, config, top_k=2
    )
    assert random.tasks.shape == (2, 6)
    difficult = acquire.propose(jax.random.key(1), "difficult", None, world, fast_planner, MODEL, candidate_set, config)
    hardest = np.sort(difficulty(candidate_set))[-20:]
    assert difficulty(difficult.candidate_tasks).min() >= hardest.min() - 1e-9
    assert difficult.scores[0] == pytest.approx(difficulty(difficult.candidate_tasks).max())
    violations = acquire.propose(
        jax.random.key(1), "violations", posterior, world, fast_planner, MODEL, candidate_set, config
    )
    assert violations.scores[0] == violations.candidate_scores.max() >= 0


@pytest.mark.parametrize(
    "acquisition, num_candidates, top_k, message",
    [
        ("thompson", 4, 1, "unknown acquisition"),
        ("random", 10**7, 1, "num_candidates must be in"),
        ("random", 4, 5, "top_k must be in"),
        ("random", 4, 0, "top_k must be in"),
        ("max_info", 4, 1, "needs a posterior"),
        ("violations", 4, 1, "needs a posterior"),
    ],
)
def test_bad_requests(acquisition, num_candidates, top_k, message, candidate_set, fast_planner):
    config = acquire.AcquisitionConfig(num_candidates=num_candidates)
    with pytest.raises(ValueError, match=message):
        acquire.propose(
            jax.random.key(0), acquisition, None, HighwayWorld(), fast_planner, MODEL, candidate_set, config, top_k
        )


def test_bad_settings():
    with pytest.raises(ValueError, match="num_candidates must be >= 1"):
        acquire.AcquisitionConfig(num_candidates=0)
    with pytest.raises(ValueError, match="entropy must be one of"):
        acquire.AcquisitionConfig(entropy="renyi")
