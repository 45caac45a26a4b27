"""The designer's rationality β integrated out (`ModelConfig.beta_prior`): the likelihood is the
brute-force mixture over the grid, its β posterior concentrates where β is identifiable, the
option is validated, the fixed-β model is what it was, and the backends run with it."""

import dataclasses
import json
import pickle

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import logsumexp

from ard_pp.errors import InvalidInputError
from ard_pp.infer import NUTSConfig, SIRConfig, SMCConfig, infer
from ard_pp.model import (
    BetaPrior,
    ModelConfig,
    ObservationData,
    beta_posterior,
    log_likelihood,
    log_posterior,
    log_posterior_unconstrained,
    log_prior,
    log_prior_unconstrained,
    model_log_likelihood,
    to_log_weights,
)

PRIOR = BetaPrior(decades=1.0, num_points=5, decades_above=1.0)  # symmetric
INTEGRATED = ModelConfig(beta=0.5, prior_low=-3.0, prior_high=3.0, num_normalisers=6, beta_prior=PRIOR)
FIXED = ModelConfig(beta=0.5, prior_low=-3.0, prior_high=3.0, num_normalisers=6)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(5)
    return ObservationData(
        proxy_features=jnp.asarray(rng.normal(size=(3, 2)), jnp.float32),
        normaliser_features=jnp.asarray(rng.normal(size=(3, 2, 6)), jnp.float32),  # (N, F, K)
        mask=jnp.ones(3),
    )


def _brute_force(theta, data, config):
    """log Σ_g p(β_g) Π_n P(w̃_n | w, β_g), written out from the IRD formula in NumPy."""
    w = np.exp(np.asarray(theta, np.float64))
    betas = config.beta * 10.0 ** np.linspace(-PRIOR.decades, PRIOR.decades_above, PRIOR.num_points)
    terms = []
    for beta in betas:
        total = 0.0
        for n in range(data.proxy_features.shape[0]):
            proxy = beta * np.asarray(data.proxy_features[n], np.float64) @ w
            normalisers = beta * np.asarray(data.normaliser_features[n], np.float64).T @ w
            total += proxy - (logsumexp(np.append(normalisers, proxy)) - np.log(normalisers.size + 1))
        terms.append(np.log(1 / len(betas)) + total)
    return logsumexp(terms)


def test_the_likelihood_is_the_mixture_over_the_grid_and_its_gradient_matches(data):
    theta = jnp.asarray([0.4, -0.9])
    value_and_gradient = jax.jit(jax.value_and_grad(lambda t: model_log_likelihood(t, data, INTEGRATED)))
    value, gradient = value_and_gradient(theta)
    np.testing.assert_allclose(value, _brute_force(theta, data, INTEGRATED), rtol=1e-5)
    step = 1e-4
    numeric = [
        (_brute_force(theta + step * e, data, INTEGRATED) - _brute_force(theta - step * e, data, INTEGRATED))
        / (2 * step)
        for e in np.eye(2)
    ]
    np.testing.assert_allclose(np.asarray(gradient), numeric, rtol=1e-3, atol=1e-4)
    # The posterior densities carry the mixture too.
    expected = float(log_prior(theta, INTEGRATED)) + _brute_force(theta, data, INTEGRATED)
    np.testing.assert_allclose(jax.jit(log_posterior, static_argnums=2)(theta, data, INTEGRATED), expected, rtol=1e-5)


def test_the_grid_and_its_prior():
    betas, log_p = INTEGRATED.beta_grid()
    np.testing.assert_allclose(betas, 0.5 * np.array([0.1, 10**-0.5, 1.0, 10**0.5, 10.0]))
    np.testing.assert_allclose(np.exp(log_p), np.full(5, 0.2))
    symmetric_normal = BetaPrior(decades=2.0, num_points=5, shape="log-normal", log10_sd=1.0, decades_above=2.0)
    normal = symmetric_normal.log_probabilities()
    np.testing.assert_allclose(np.exp(normal).sum(), 1.0)
    assert np.argmax(normal) == 2 and np.isclose(normal[1], normal[3])
    assert FIXED.beta_grid()[0].tolist() == [0.5]


def test_the_default_grid_stops_at_the_assumed_beta():
    """By default the designer may be less rational than assumed, never more: 9 points from 0.01x
    to 1x; `decades_above` reaches above (the symmetric grid: decades_above = decades)."""
    np.testing.assert_allclose(BetaPrior().exponents(), np.linspace(-2.0, 0.0, 9))
    np.testing.assert_allclose(BetaPrior(decades_above=2.0).exponents(), np.linspace(-2.0, 2.0, 9))
    np.testing.assert_allclose(BetaPrior(decades=1.0, num_points=3, decades_above=0.5).exponents(), [-1.0, -0.25, 0.5])
    numpy_numbers = BetaPrior(decades=np.float32(1.0), num_points=3, decades_above=np.int64(1))  # NumPy's reals too
    np.testing.assert_allclose(numpy_numbers.exponents(), [-1.0, 0.0, 1.0])
    betas, _ = ModelConfig(beta=0.1, beta_prior=BetaPrior()).beta_grid()
    assert betas.max() == pytest.approx(0.1) and betas.min() == pytest.approx(0.001)


def test_a_prior_pickled_before_decades_above_keeps_its_symmetric_grid():
    """A service snapshot of a session made when every grid was symmetric unpickles to that grid;
    a prior pickled now keeps its own."""
    now = BetaPrior(decades=1.5, num_points=7)
    assert pickle.loads(pickle.dumps(now)) == now
    state = now.__reduce_ex__(pickle.HIGHEST_PROTOCOL)[2]

    class Before:  # pickles as a BetaPrior made before decades_above: the class by reference, its old state
        def __reduce__(self):
            return object.__new__, (BetaPrior,), {k: v for k, v in state.items() if k != "decades_above"}

    old = pickle.loads(pickle.dumps(Before(), pickle.HIGHEST_PROTOCOL))
    assert isinstance(old, BetaPrior) and old.decades_above == 1.5
    np.testing.assert_allclose(old.exponents(), np.linspace(-1.5, 1.5, 7))


def test_beta_and_the_scale_of_w_are_one_parameter(data):
    """Only β·w enters the likelihood: (θ, cβ) and (θ + log c, β) are indistinguishable."""
    theta = jnp.asarray([0.4, -0.9])
    scaled = ModelConfig(beta=0.5 * np.e, prior_low=-3.0, prior_high=3.0, num_normalisers=6)
    likelihood = jax.jit(log_likelihood)
    np.testing.assert_allclose(
        likelihood(theta, data, scaled.beta), likelihood(theta + 1.0, data, FIXED.beta), rtol=1e-5
    )


def _synthetic(rng, beta, weights, num_observations, num_normalisers):
    """Observations from the IRD designer: each proxy is one of the normalisers' behaviours, drawn
    with probability ∝ exp(β w·φ̄)."""
    features = rng.normal(size=(num_observations, len(weights), num_normalisers)) * 3.0
    proxies = []
    for n in range(num_observations):
        logits = beta * weights @ features[n]
        p = np.exp(logits - logits.max())
        proxies.append(features[n][:, rng.choice(num_normalisers, p=p / p.sum())])
    return ObservationData(
        jnp.asarray(np.array(proxies), jnp.float32),
        jnp.asarray(features, jnp.float32),
        jnp.ones(num_observations),
    )


def test_the_beta_posterior_concentrates_on_the_true_beta_when_the_scale_of_w_is_known():
    """With the prior box pinning θ near log w* = 0, β is identifiable: the designer's true β
    (10x the assumed one) gets most of the posterior's mass."""
    rng = np.random.default_rng(0)
    data = _synthetic(rng, beta=1.0, weights=np.ones(3), num_observations=40, num_normalisers=100)
    symmetric = BetaPrior(decades=2.0, num_points=9, decades_above=2.0)
    config = ModelConfig(beta=0.1, prior_low=-0.05, prior_high=0.05, beta_prior=symmetric)
    theta = jax.random.uniform(jax.random.key(1), (500, 3), minval=-0.05, maxval=0.05)
    log_w = jax.jit(jax.vmap(lambda t: model_log_likelihood(t, data, config)))(theta)
    probabilities = np.asarray(
        jax.jit(beta_posterior, static_argnums=3)(theta, log_w - jax.nn.logsumexp(log_w), data, config)
    )
    betas, _ = config.beta_grid()
    assert np.isclose(probabilities.sum(), 1.0, atol=1e-5)
    assert betas[np.argmax(probabilities)] == pytest.approx(1.0)
    near = np.abs(np.log10(betas)) <= 0.5 + 1e-9
    assert probabilities[near].sum() > 0.9


@pytest.mark.parametrize(
    ("settings", "field"),
    [
        ({"num_points": 1}, "beta_prior.num_points"),
        ({"num_points": 2.5}, "beta_prior.num_points"),
        ({"decades": 0.0}, "beta_prior.decades"),
        ({"decades": float("inf")}, "beta_prior.decades"),
        ({"shape": "uniform"}, "beta_prior.shape"),
        ({"log10_sd": -1.0}, "beta_prior.log10_sd"),
        ({"decades_above": -0.5}, "beta_prior.decades_above"),
        ({"decades_above": 10.5}, "beta_prior.decades_above"),
        ({"decades_above": float("nan")}, "beta_prior.decades_above"),
        ({"decades_above": True}, "beta_prior.decades_above"),
        ({"decades_above": np.True_}, "beta_prior.decades_above"),
        ({"decades": True}, "beta_prior.decades"),
    ],
)
def test_bad_beta_priors_name_their_field(settings, field):
    with pytest.raises(InvalidInputError) as error:
        BetaPrior(**settings)
    assert error.value.field == field


def test_a_beta_prior_must_be_a_beta_prior():
    with pytest.raises(InvalidInputError) as error:
        ModelConfig(beta_prior=(0.1, 1.0))  # type: ignore[arg-type]
    assert error.value.field == "beta_prior"


def test_the_fixed_beta_model_computes_what_it_did(data):
    """Without a β prior the densities trace exactly the fixed-β formulas (so every backend's
    result is bit-for-bit what it was)."""
    assert FIXED.beta_prior is None and ModelConfig() == ModelConfig(beta_prior=None)
    theta, z = jnp.asarray([0.4, -0.9]), jnp.asarray([0.2, 1.1])

    def old_unconstrained(z):
        return log_prior_unconstrained(z, FIXED) + log_likelihood(to_log_weights(z, FIXED), data, FIXED.beta)

    def old_constrained(theta):
        return log_prior(theta, FIXED) + log_likelihood(theta, data, FIXED.beta)

    new_unconstrained = jax.make_jaxpr(lambda z: log_posterior_unconstrained(z, data, FIXED))(z)
    assert str(new_unconstrained) == str(jax.make_jaxpr(old_unconstrained)(z))
    new_constrained = jax.make_jaxpr(lambda t: log_posterior(t, data, FIXED))(theta)
    assert str(new_constrained) == str(jax.make_jaxpr(old_constrained)(theta))
    assert model_log_likelihood(theta, data, FIXED) == log_likelihood(theta, data, FIXED.beta)


def test_sir_conditions_on_the_mixture_one_observation_at_a_time_as_on_all_at_once(data):
    """The mixture does not factorise over observations: SIR's increment is the ratio of the
    likelihoods of all rows and of the rows seen before, so two steps weigh as one."""
    config = SIRConfig(num_particles=64, resample_threshold=0.0, batch_size=0)  # never resample
    features, key = ("a", "b"), jax.random.key(2)
    first = infer("sir", key, ObservationData(*(x[:2] for x in data)), INTEGRATED, features, config)
    both = infer("sir", key, data, INTEGRATED, features, config, previous=first)
    theta = jnp.asarray(first.log_reward_weights[0])
    log_w = np.asarray(jax.jit(jax.vmap(lambda t: model_log_likelihood(t, data, INTEGRATED)))(theta))
    np.testing.assert_allclose(both.log_importance_weights[0], log_w - logsumexp(log_w), atol=2e-4)


@pytest.mark.slow  # compiles SMC and NUTS afresh (~10 s); `make test-slow`
@pytest.mark.parametrize(
    "config",
    [
        SMCConfig(num_particles=64),
        NUTSConfig(num_chains=1, num_warmup=20, num_draws=20, num_init_candidates=8, min_ess=0),
    ],
    ids=["smc", "nuts"],
)
def test_the_other_backends_run_with_beta_integrated_out(data, config):
    backend = "smc" if isinstance(config, SMCConfig) else "mcmc"
    posterior = infer(backend, jax.random.key(0), data, INTEGRATED, ("a", "b"), config)
    draws = posterior.log_reward_weights
    assert np.all(np.isfinite(draws)) and np.all((draws >= -3.0) & (draws <= 3.0))


def _run(model, factor, covered, regret=0.1):
    return {
        "model": model,
        "factor": factor,
        "covered": covered,
        "centred_covered": covered,
        "interval_low": [-1.0] * len(covered),
        "interval_high": [1.0] * len(covered),
        "regret_posterior": regret,
        "regret_proxy": regret,
        "seconds": 1.0,
        "beta_grid": [0.01, 0.1, 1.0],
        "beta_posterior": [0.2, 0.3, 0.5],
        "beta_posterior_mean_log10_factor": 0.3,
    }


def test_the_calibration_summary_counts_coverage_per_cell_and_compares_it_with_fixed_beta():
    from benchmarks.beta_calibration import FACTORS, summarise

    runs = {}
    for seed in range(2):
        for factor in FACTORS:
            runs[f"f{factor}{seed}"] = _run("fixed", factor, [True, False])
            runs[f"i{factor}{seed}"] = _run("integrated", factor, [True, seed == 0 or factor != 10.0])
            runs[f"r{factor}{seed}"] = _run("replay", factor, [True, True])
    summary = summarise(runs)
    cells = {(c["factor"], c["model"]): c for c in summary["cells"]}
    assert cells[(1.0, "fixed")]["coverage"] == 0.5 and cells[(1.0, "fixed")]["coverage_all_features"] == 0.0
    assert cells[(10.0, "integrated")]["coverage"] == 0.75 and cells[(10.0, "integrated")]["seeds"] == 2
    assert cells[(1.0, "integrated")]["beta_posterior_mean"] == [0.2, 0.3, 0.5]
    assert summary["coverage_at_least_fixed_everywhere"] == {
        "integrated": True,
        "replay": True,
        "lognormal": False,
        "ceiling": False,
    }
    # The oracle (β fixed at the designer's own) is a reference: summarised, never judged against fixed.
    runs["o1.0"] = {**_run("fixed", 1.0, [True, True]), "model": "oracle"}
    summary = summarise(runs)
    assert "oracle" not in summary["coverage_at_least_fixed_everywhere"]
    assert {(c["factor"], c["model"]) for c in summary["cells"]} >= {(1.0, "oracle")}
    runs["f10.00"] = _run("fixed", 10.0, [True, True])
    runs["f10.01"] = _run("fixed", 10.0, [True, True])
    assert not summarise(runs)["coverage_at_least_fixed_everywhere"]["integrated"]


def test_the_readme_block_is_the_one_the_calibration_results_make():
    from benchmarks import beta_calibration, readme_block

    current = readme_block.readme_block(beta_calibration.BEGIN, beta_calibration.END)
    assert current is not None, f"README.md lacks the block generated by {beta_calibration.SCRIPT}"
    assert current == beta_calibration.table(), "stale: run python -m benchmarks.beta_calibration --write"


def test_a_study_on_another_world_says_which_and_refuses_to_mix_files(tmp_path):
    from benchmarks.beta_calibration import FACTORS, Sizes, load_runs, table, write_results

    runs = {f"f{factor}": _run("fixed", factor, [True, False]) for factor in FACTORS}
    runs |= {f"i{factor}": _run("integrated", factor, [True, True]) for factor in FACTORS}
    write_results(str(tmp_path), Sizes(), runs, ["a", "b"], False, "highway", "quick")
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["world"] == "highway" and results["date"] != "2026-12-16"  # recorded when written
    text = table(results)
    assert "highway on its `quick` planner" in text and "the world's initial environments" in text
    (tmp_path / "runs.json").write_text(
        json.dumps({"sizes": dataclasses.asdict(Sizes()), "world": "highway", "runs": {}})
    )
    with pytest.raises(SystemExit, match="written on world 'highway'"):
        load_runs(str(tmp_path / "runs.json"), Sizes(), "lavaland")
