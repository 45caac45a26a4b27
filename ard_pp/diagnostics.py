"""Posterior diagnostics: the posterior as an ArviZ DataTree, ESS / R-hat / MCSE, a summary table,
and plain-language warnings.

ESS and R-hat are BlackJAX's rank-normalised estimators (Vehtari et al. 2021), which agree with
ArviZ's; tests check that. Particle sets (SIR, SMC) are not chains: their ESS is Kish's weight ESS
capped by the number of distinct particles, with the Pareto k̂ of their log weights beside it.
"""

from __future__ import annotations

import arviz as az
import blackjax.diagnostics as bjd
import jax.numpy as jnp
import numpy as np
import pandas as pd

from ard_pp.infer.posterior import Posterior

# Thresholds of the warnings (Vehtari et al. 2021; Vehtari et al. 2024 for k̂).
RHAT_LIMIT = 1.01
MIN_ESS_PER_CHAIN = 100
KHAT_LIMIT = 0.7

# Info entries with one value per draw go to sample_stats; the rest become attributes.
_PER_DRAW = ("acceptance_rate", "diverging", "num_integration_steps")


def to_datatree(posterior: Posterior):
    """The posterior as an ArviZ DataTree: group `posterior` with `log_weights` and `weights`
    (chain, draw, feature), group `sample_stats` with what the backend knows per draw
    (acceptance, divergences, log importance weights), scalar info as attributes."""
    draws = np.asarray(posterior.log_reward_weights, dtype=np.float64)
    sample_stats = {"log_particle_weight": np.asarray(posterior.log_importance_weights, dtype=np.float64)}
    attrs: dict[str, object] = {"backend": posterior.backend, "num_observations": posterior.num_observations}
    for name, value in posterior.info.items():
        value = np.asarray(value)
        if value.dtype == bool:  # netCDF has no boolean type
            value = value.astype(np.int8)
        if name in _PER_DRAW and value.shape == draws.shape[:2]:
            sample_stats[name] = value
        elif value.size == 1:
            attrs[name] = value.item()
        else:
            attrs[name] = value.tolist()
    tree = az.from_dict(
        {"posterior": {"log_weights": draws, "weights": np.exp(draws)}, "sample_stats": sample_stats},
        dims={"log_weights": ["feature"], "weights": ["feature"]},
        coords={"feature": list(posterior.features)},
    )
    tree.attrs.update(attrs)
    tree["sample_stats"].attrs.update(attrs)
    return tree


def to_netcdf_bytes(posterior: Posterior) -> bytes:
    """The DataTree as netCDF bytes (for storage and the wire)."""
    import os
    import tempfile

    tree = to_datatree(posterior)
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "posterior.nc")
        tree.to_netcdf(path)
        with open(path, "rb") as handle:
            return handle.read()


def ess_bulk(posterior: Posterior) -> np.ndarray:
    """Bulk ESS (F,) of θ across chains (draws treated as a chain sequence)."""
    return np.asarray(bjd.ess_bulk(jnp.asarray(posterior.log_reward_weights)))


def ess_tail(posterior: Posterior, prob: float = 0.9) -> np.ndarray:
    """Tail ESS (F,) of θ at the (1 ∓ prob)/2 quantiles."""
    return np.asarray(bjd.ess_tail(jnp.asarray(posterior.log_reward_weights), prob=prob))


def rhat(posterior: Posterior) -> np.ndarray:
    """Rank-normalised split R-hat (F,); NaN with a single chain too short to split."""
    return np.asarray(bjd.rhat(jnp.asarray(posterior.log_reward_weights)))


def pareto_khat(posterior: Posterior) -> float:
    """Pareto k̂ of the log importance weights (NaN when they are uniform)."""
    log_p = np.asarray(posterior.log_importance_weights).reshape(-1)
    if not is_weighted(posterior):
        return float("nan")
    _, khat = bjd.psis_weights(jnp.asarray(log_p))
    return float(khat)


def is_weighted(posterior: Posterior) -> bool:
    """Whether the draws carry non-uniform importance weights."""
    return bool(np.ptp(posterior.log_importance_weights) > 1e-12)


def is_particle_set(posterior: Posterior) -> bool:
    """Particle methods (SIR, SMC) give weighted, possibly duplicated draws, not chains."""
    return posterior.backend.startswith(("sir", "smc"))


def unique_draws(posterior: Posterior) -> int:
    """How many distinct draws there are (resampling duplicates particles)."""
    return len(np.unique(posterior.log_reward_weights.reshape(-1, posterior.log_reward_weights.shape[-1]), axis=0))


def particle_ess(posterior: Posterior) -> float:
    """An ESS for a particle set: Kish's weight ESS, capped by the number of distinct particles."""
    return float(min(posterior.weight_ess(), unique_draws(posterior)))


def summary(posterior: Posterior, ci_prob: float = 0.9) -> pd.DataFrame:
    """One row per feature (of θ = log w): mean, sd, an equal-tailed interval, ESS, R-hat, MCSE.

    The interval's kind and probability are in the column names (`eti90_lb`, `eti90_ub`) and in
    `DataFrame.attrs["interval"]`. Weighted particles use weighted moments and quantiles, their
    ESS is Kish's weight ESS, and the table gains `weight_ess` and `pareto_k`.
    """
    if not 0 < ci_prob < 1:
        raise ValueError(f"ci_prob must be in (0, 1), got {ci_prob}")
    percent = round(ci_prob * 100)
    low, high = f"eti{percent}_lb", f"eti{percent}_ub"
    quantiles = posterior.quantiles([(1 - ci_prob) / 2, (1 + ci_prob) / 2])
    table = pd.DataFrame(
        {"mean": posterior.mean(), "sd": posterior.sd(), low: quantiles[0], high: quantiles[1]},
        index=pd.Index(posterior.features, name="feature"),
    )
    if is_particle_set(posterior):
        ess = particle_ess(posterior)
        table["ess_bulk"] = ess
        table["ess_tail"] = np.nan
        table["r_hat"] = np.nan
        table["mcse_mean"] = table["sd"] / np.sqrt(ess)
        table["weight_ess"] = posterior.weight_ess()
        table["unique_particles"] = unique_draws(posterior)
        table["pareto_k"] = pareto_khat(posterior)
    else:
        table["ess_bulk"] = ess_bulk(posterior)
        table["ess_tail"] = ess_tail(posterior, ci_prob)
        table["r_hat"] = rhat(posterior) if posterior.num_chains > 1 else np.nan
        tree = to_datatree(posterior)
        table["mcse_mean"] = az.mcse(tree, var_names=["log_weights"])["log_weights"].values
    table.attrs["interval"] = f"equal-tailed, {percent}%"
    table.attrs["backend"] = posterior.backend
    return table


def warnings(posterior: Posterior) -> list[str]:
    """Plain-language problems with the posterior (empty when none is found)."""
    found = []
    if is_particle_set(posterior):
        weight_ess = posterior.weight_ess()
        if weight_ess < 0.1 * posterior.num_draws:
            found.append(
                f"weight ESS is {weight_ess:.0f} of {posterior.num_draws} particles: the weights are degenerate"
            )
        unique = unique_draws(posterior)
        if unique < 0.1 * posterior.num_draws:
            found.append(f"only {unique} distinct particles of {posterior.num_draws}: the particle set has collapsed")
        before = posterior.info.get("weight_ess_before_resampling")
        if before is not None and float(before) < 0.01 * posterior.num_draws:
            found.append(f"the last update left a weight ESS of {float(before):.0f} before resampling")
        khat = pareto_khat(posterior)
        if khat > KHAT_LIMIT:
            found.append(f"Pareto k-hat {khat:.2f} > {KHAT_LIMIT}: importance weights are unreliable")
        elif np.isnan(khat) and is_weighted(posterior):
            found.append("Pareto k-hat could not be estimated: the weights' tail is too extreme")
        return found
    if posterior.num_chains > 1:
        values = rhat(posterior)
        bad = [f for f, r in zip(posterior.features, values) if not r < RHAT_LIMIT]
        if bad:
            found.append(f"R-hat >= {RHAT_LIMIT} for {bad} (max {np.nanmax(values):.3f}): chains disagree")
    ess = ess_bulk(posterior)
    limit = MIN_ESS_PER_CHAIN * posterior.num_chains
    low_ess = [f for f, e in zip(posterior.features, ess) if not e >= limit]
    if low_ess:
        found.append(f"bulk ESS below {limit} for {low_ess} (min {np.nanmin(ess):.0f})")
    divergent = int(np.sum(posterior.info.get("diverging", 0)))
    if divergent:
        found.append(f"{divergent} divergent transitions")
    return found
