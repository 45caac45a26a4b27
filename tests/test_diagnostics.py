"""Diagnostics: agreement with ArviZ on the same draws, the DataTree layout, the summary table,
and warnings that fire on a deliberately broken posterior (and stay quiet on a good one)."""

import dataclasses

import arviz as az
import jax
import numpy as np
import pytest

from ard_pp import diagnostics
from ard_pp.infer import Posterior, infer
from tests.test_infer import BACKENDS as INFER_CASES

FEATURES = ("a", "b", "c")


def chains_posterior(draws: np.ndarray, backend: str = "mcmc-nuts", **info) -> Posterior:
    num = draws.shape[0] * draws.shape[1]
    return Posterior(draws, np.full(draws.shape[:2], -np.log(num)), backend, FEATURES, 2, info)


@pytest.fixture(scope="module")
def mixed():
    rng = np.random.default_rng(0)
    # AR(1) chains: autocorrelated but well mixed.
    draws = np.zeros((4, 800, 3))
    for t in range(1, 800):
        draws[:, t] = 0.6 * draws[:, t - 1] + rng.normal(size=(4, 3))
    return chains_posterior(draws, acceptance_rate=rng.random((4, 800)), diverging=np.zeros((4, 800), bool))


@pytest.fixture(scope="module")
def stuck():
    rng = np.random.default_rng(1)
    draws = rng.normal(size=(4, 800, 3))
    draws[0] += 5.0  # one chain sits somewhere else
    return chains_posterior(draws)


def test_ess_and_rhat_equal_arviz_on_the_same_draws(mixed, stuck):
    """BlackJAX computes in float32 and ArviZ in float64: agreement to 1% on ESS (values near 7 for
    the stuck chains), 1e-4 on R-hat."""
    for posterior in (mixed, stuck):
        tree = diagnostics.to_datatree(posterior)
        arviz_bulk = az.ess(tree, var_names=["log_reward_weight"])["log_reward_weight"].values
        np.testing.assert_allclose(diagnostics.ess_bulk(posterior), arviz_bulk, rtol=1e-2)
        arviz_tail = az.ess(tree, var_names=["log_reward_weight"], method="tail", prob=(0.05, 0.95))[
            "log_reward_weight"
        ].values
        np.testing.assert_allclose(diagnostics.ess_tail(posterior), arviz_tail, rtol=1e-2)
        np.testing.assert_allclose(
            diagnostics.rhat(posterior),
            az.rhat(tree, var_names=["log_reward_weight"])["log_reward_weight"].values,
            rtol=1e-4,
        )


def test_datatree_layout(mixed):
    tree = diagnostics.to_datatree(mixed)
    assert tree["posterior"]["log_reward_weight"].dims == ("chain", "draw", "feature")
    assert list(tree["posterior"]["feature"].values) == list(FEATURES)
    np.testing.assert_allclose(tree["posterior"]["reward_weight"].values, np.exp(mixed.log_reward_weights))
    assert set(tree["sample_stats"].data_vars) >= {"acceptance_rate", "diverging"}
    assert "particles" not in tree.children  # chains are exported as they are
    assert tree.attrs["backend"] == "mcmc-nuts"


def test_netcdf_round_trip(mixed, tmp_path):
    data = diagnostics.to_netcdf_bytes(mixed)
    path = tmp_path / "p.nc"
    path.write_bytes(data)
    tree = az.from_netcdf(str(path))
    np.testing.assert_allclose(tree["posterior"]["log_reward_weight"].values, mixed.log_reward_weights)


def test_summary_states_its_interval_and_matches_numpy(mixed):
    table = diagnostics.summary(mixed, ci_prob=0.9)
    assert table.attrs["interval"] == "equal-tailed, 90%"
    assert list(table.columns[:4]) == ["mean", "sd", "eti90_lb", "eti90_ub"]
    flat = mixed.log_reward_weights.reshape(-1, 3)
    np.testing.assert_allclose(table["mean"], flat.mean(axis=0), atol=1e-9)
    np.testing.assert_allclose(table["eti90_lb"], np.quantile(flat, 0.05, axis=0), atol=0.02)
    assert np.all(table["r_hat"] < 1.01) and np.all(table["mcse_mean"] > 0)


def test_warnings_flag_a_non_mixed_chain_and_not_a_good_one(mixed, stuck):
    assert diagnostics.warnings(mixed) == []
    found = diagnostics.warnings(stuck)
    assert any("R-hat" in w for w in found), found


def test_particle_sets_report_weight_ess_and_pareto_k():
    rng = np.random.default_rng(2)
    draws = rng.normal(size=(1, 2000, 3))
    heavy = rng.exponential(size=2000) * 1.2  # weights with a Pareto tail of index ~1.2
    log_p = heavy - np.logaddexp.reduce(heavy)
    posterior = Posterior(draws, log_p[None], "sir", FEATURES, 1, {})
    table = diagnostics.summary(posterior)
    assert {"weight_ess", "pareto_k", "unique_particles"} <= set(table.columns)
    assert table["weight_ess"].iloc[0] == pytest.approx(1 / np.sum(np.exp(2 * log_p)))
    assert table["pareto_k"].iloc[0] > 0.7
    assert any("k-hat" in w for w in diagnostics.warnings(posterior))
    # Weighted moments.
    p = np.exp(log_p)
    np.testing.assert_allclose(table["mean"], p @ draws[0], atol=1e-9)


@pytest.mark.parametrize("shape", [0.2, 0.5, 0.9, 1.3])
def test_pareto_khat_recovers_the_tail_shape_of_the_weights(shape):
    """Weights 1 + X with X generalised-Pareto of shape k have a tail of shape k: PSIS's k̂ (ArviZ)
    finds it within its sampling noise (sd ~0.05 with 4000 weights; the fit regularises towards
    0.5, hence the margin); near-equal weights give a small k̂, equal ones none."""
    rng = np.random.default_rng(int(shape * 10))
    draws = rng.normal(size=(1, 4000, 3))
    log_w = np.log1p((rng.uniform(size=4000) ** -shape - 1) / shape)  # 1 + GPD(k, scale 1)
    posterior = Posterior(draws, (log_w - np.logaddexp.reduce(log_w))[None], "sir", FEATURES, 1, {})
    assert diagnostics.pareto_khat(posterior) == pytest.approx(shape, abs=0.2)
    assert (diagnostics.pareto_khat(posterior) > diagnostics.KHAT_LIMIT) == (shape > 0.7)
    near_uniform = rng.normal(0.0, 0.01, 4000)
    assert diagnostics.psis_khat(near_uniform) < 0.3
    assert np.isnan(diagnostics.psis_khat(np.zeros(4000)))


def test_sir_reports_the_pareto_k_of_its_last_reweighting():
    """SIR resamples after every observation, which leaves equal weights: its k̂ is that of the
    weights the reweighting gave before resampling (kept in its info and in the export)."""
    from tests.test_infer import CONFIG, toy_data

    # test_infer's plain SIR (its compiled program, as the ArviZ cases below).
    posterior = infer("sir", jax.random.key(0), toy_data("joint"), CONFIG, ("a", "b"), INFER_CASES["sir"])
    assert not diagnostics.is_weighted(posterior)
    before = posterior.info["log_importance_weights_before_resampling"]
    khat = diagnostics.summary(posterior)["pareto_k"].iloc[0]
    assert np.isfinite(khat) and khat == diagnostics.psis_khat(before)
    # From the prior, three observations at once: the weights are the likelihood's, a light tail.
    assert khat < diagnostics.KHAT_LIMIT
    tree = diagnostics.to_datatree(posterior)
    np.testing.assert_allclose(tree["particles"]["log_importance_weight_before_resampling"].values, before[0])


def test_collapsed_particles_are_flagged():
    draws = np.repeat(np.random.default_rng(3).normal(size=(1, 5, 3)), 200, axis=1)  # 5 distinct of 1000
    posterior = Posterior(draws, np.full((1, 1000), -np.log(1000)), "sir", FEATURES, 1, {})
    assert any("collapsed" in w for w in diagnostics.warnings(posterior))
    assert diagnostics.particle_ess(posterior) == 5


# --- What ArviZ reads from the export, for every backend -------------------------------------------

# test_infer's settings on test_infer's toy data, so a run compiles each backend's programs once for
# both files (its compilation cache); the stopping rule's fields are not part of what is compiled.
ARVIZ_CASES = {
    "sir": INFER_CASES["sir"],
    "sir-rejuvenated": INFER_CASES["sir-rejuvenated"],
    "smc": INFER_CASES["smc"],
    "smc-weighted": dataclasses.replace(INFER_CASES["smc"], final_mcmc_steps=0),  # ends on weighted particles
    "mcmc": dataclasses.replace(INFER_CASES["mcmc"], min_ess=0.0),  # one block: the export, not the sampler
    "rwm": INFER_CASES["rwm"],
}


@pytest.mark.parametrize("name", list(ARVIZ_CASES))
def test_arviz_reads_the_export_right(name):
    """az.summary on the DataTree gives our (weighted) means within Monte-Carlo error, and ArviZ's
    ESS is not larger than ours: the particle sets' export is resampled to equal weights."""
    from tests.test_infer import CONFIG, toy_data

    backend = name.split("-")[0]
    posterior = infer(backend, jax.random.key(3), toy_data("joint"), CONFIG, ("a", "b"), ARVIZ_CASES[name])
    ours = diagnostics.summary(posterior)
    tree = diagnostics.to_datatree(posterior, seed=5)
    theirs = az.summary(tree, var_names=["log_reward_weight"])
    # The export's Monte-Carlo error on top of ours: 4 of each MCSE.
    tolerance = 4 * ours["mcse_mean"].values + 4 * theirs["mcse_mean"].values
    np.testing.assert_array_less(np.abs(theirs["mean"].values - ours["mean"].values), tolerance)
    if diagnostics.is_particle_set(posterior):
        assert tree.attrs["resampling_seed"] == 5
        assert tree["posterior"].sizes["draw"] == int(0.8 * diagnostics.particle_ess(posterior))
        np.testing.assert_array_less(theirs["ess_bulk"].values, ours["particle_ess"].values)
        particles = tree["particles"]
        np.testing.assert_allclose(particles["log_reward_weight"].values, posterior.flat()[0])
        np.testing.assert_allclose(np.exp(particles["log_importance_weight"].values), posterior.flat()[1], rtol=1e-5)
    else:
        # The same draws and estimator (BlackJAX in float32, ArviZ in float64: 1% apart at most).
        np.testing.assert_array_less(theirs["ess_bulk"].values, 1.01 * ours["ess_bulk"].values)


def test_the_old_names_still_work_with_a_deprecation_warning():
    rng = np.random.default_rng(4)
    draws = rng.normal(size=(1, 500, 3))
    renamed = [pytest.warns(DeprecationWarning, match=name) for name in ("log_reward_weights", "log_importance")]
    with renamed[0], renamed[1]:
        posterior = Posterior(
            log_weights=draws,
            log_particle_weights=np.full((1, 500), -np.log(500)),
            backend="sir",
            features=FEATURES,
            num_observations=1,
            info={},
        )
    with pytest.warns(DeprecationWarning, match="log_reward_weights"):
        np.testing.assert_array_equal(posterior.log_weights, draws)
    with pytest.warns(DeprecationWarning, match="log_importance_weights"):
        assert posterior.log_particle_weights.shape == (1, 500)
    table = diagnostics.summary(posterior)
    assert "ess_bulk" not in table.columns and "r_hat" not in table.columns
    with pytest.warns(DeprecationWarning, match="particle_ess"):
        np.testing.assert_array_equal(table["ess_bulk"], table["particle_ess"])
    with pytest.warns(DeprecationWarning, match="particle_ess"):
        np.testing.assert_array_equal(diagnostics.ess_bulk(posterior), table["particle_ess"])
