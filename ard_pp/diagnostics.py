"""Posterior diagnostics: the posterior as an ArviZ DataTree, ESS / R-hat / MCSE, a summary table,
and plain-language warnings.

ESS and R-hat are BlackJAX's rank-normalised estimators (Vehtari et al. 2021), which agree with
ArviZ's; tests check that. Particle sets (SIR, SMC) are not chains: their ESS is Kish's weight ESS
capped by the number of distinct particles, with the PSIS Pareto k̂ (ArviZ) of their importance
weights beside it.
"""

from __future__ import annotations

import warnings as _warnings

import arviz as az
import blackjax.diagnostics as bjd
import jax.numpy as jnp
import numpy as np
import pandas as pd
from arviz_stats.base.array import array_stats  # ArviZ's array functions (arviz >= 1 installs arviz-stats)
from xarray import DataTree

from ard_pp.infer.posterior import Posterior

# Thresholds of the warnings (Vehtari et al. 2021; Vehtari et al. 2024 for k̂).
RHAT_LIMIT = 1.01
MIN_ESS_PER_CHAIN = 100
KHAT_LIMIT = 0.7

# Info entries with one value per draw go to sample_stats, those with one per particle to the
# group `particles`; the rest become attributes.
_PER_DRAW = ("acceptance_rate", "diverging", "num_integration_steps")
# SIR's info: the importance weights of its last reweighting, before it resampled them.
BEFORE_RESAMPLING = "log_importance_weights_before_resampling"
_PER_PARTICLE = {BEFORE_RESAMPLING: "log_importance_weight_before_resampling"}  # info name -> variable

# A particle set exported for ArviZ holds this fraction of its ESS in equally weighted draws (see
# `to_datatree`). ArviZ's ESS estimate of exchangeable draws scatters around their number (sd ~5%,
# up to +20% seen with 2000 draws); the margin keeps it from reporting more effective draws than
# the particles hold.
EXPORT_ESS_FRACTION = 0.8


def equal_weight_draws(posterior: Posterior, seed: int = 0, num_draws: int | None = None) -> np.ndarray:
    """Equally weighted, shuffled draws (num_draws, F) of θ from a weighted particle set.

    Systematic resampling (BlackJAX) of the particles in a seeded random order, then a seeded
    shuffle, so the draws are exchangeable. `num_draws` defaults to ⌊0.8 · particle ESS⌋.
    """
    import jax
    from blackjax.smc.resampling import systematic

    draws, probabilities = posterior.flat()
    if num_draws is None:
        num_draws = max(1, int(EXPORT_ESS_FRACTION * particle_ess(posterior)))
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(draws))
    index = np.asarray(systematic(jax.random.key(seed), jnp.asarray(probabilities[order]), num_draws))
    return draws[order][index][rng.permutation(num_draws)]


def to_datatree(posterior: Posterior, seed: int = 0) -> DataTree:
    """The posterior as an ArviZ DataTree that ArviZ reads correctly.

    Group `posterior` holds equally weighted draws, so `az.summary`, `az.ess` and the plots are
    right: MCMC chains as they are (chain, draw); a particle set (SIR, SMC) resampled to
    ⌊0.8 · ESS⌋ shuffled draws in one chain (`equal_weight_draws`; the seed is the attribute
    `resampling_seed`), so ArviZ's ESS of them does not exceed the particles'. Variables:
    `log_reward_weight` (θ = log w) and `reward_weight` (w), dims (chain, draw, feature).

    A particle set also gets group `particles` with the raw particles, `log_reward_weight`
    (particle, feature), and their normalised `log_importance_weight` (particle,); after SIR, also
    the weights its last reweighting gave before resampling,
    `log_importance_weight_before_resampling` (particle,). MCMC runs get
    `sample_stats` with what the backend knows per draw (acceptance, divergences). Scalar info
    goes into the attributes.
    """
    attrs: dict[str, object] = {"backend": posterior.backend, "num_observations": posterior.num_observations}
    per_draw: dict[str, np.ndarray] = {}
    per_particle: dict[str, np.ndarray] = {}
    chain_shape = posterior.log_reward_weights.shape[:2]
    for name, value in posterior.info.items():
        value = np.asarray(value)
        if value.dtype == bool:  # netCDF has no boolean type
            value = value.astype(np.int8)
        if name in _PER_DRAW and value.shape == chain_shape:
            per_draw[name] = value
        elif name in _PER_PARTICLE and value.size == posterior.num_draws:
            per_particle[_PER_PARTICLE[name]] = value.reshape(1, -1)
        elif value.size == 1:
            attrs[name] = value.item()
        else:
            attrs[name] = value.tolist()
    groups: dict[str, dict[str, np.ndarray]] = {}
    dims = {"log_reward_weight": ["feature"], "reward_weight": ["feature"]}
    if is_particle_set(posterior):
        draws = equal_weight_draws(posterior, seed)[None]
        draws_flat, probabilities = posterior.flat()
        groups["particles"] = {
            "log_reward_weight": draws_flat[None].astype(np.float64),
            "log_importance_weight": np.log(probabilities)[None],
            **per_particle,
        }
        attrs.update(
            resampling_seed=seed,
            resampling=f"systematic, {EXPORT_ESS_FRACTION} x particle ESS equally weighted draws, shuffled",
            particle_ess=particle_ess(posterior),
        )
    else:
        draws = np.asarray(posterior.log_reward_weights, dtype=np.float64)
        if per_draw:
            groups["sample_stats"] = per_draw
    groups["posterior"] = {"log_reward_weight": draws, "reward_weight": np.exp(draws)}
    tree: DataTree = az.from_dict(groups, dims=dims, coords={"feature": list(posterior.features)})
    if "particles" in groups:
        # from_dict reads every group as (chain, draw, ...): the particles are one "chain".
        particles = tree["particles"].to_dataset().isel(chain=0, drop=True).rename({"draw": "particle"})
        tree["particles"] = particles
    tree.attrs.update(attrs)
    tree["posterior"].attrs.update(attrs)
    return tree


def to_netcdf_bytes(posterior: Posterior, seed: int = 0) -> bytes:
    """The DataTree as netCDF bytes (for storage and the wire)."""
    import os
    import tempfile

    tree = to_datatree(posterior, seed)
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "posterior.nc")
        tree.to_netcdf(path)
        with open(path, "rb") as handle:
            return handle.read()


def ess_bulk(posterior: Posterior) -> np.ndarray:
    """Bulk ESS (F,) of θ across MCMC chains.

    A particle set (SIR, SMC) is not a chain and has no bulk ESS: for one, this returns its
    `particle_ess` per feature with a DeprecationWarning (what ard-pp <= 0.1 reported under this
    name); call `particle_ess` instead.
    """
    if is_particle_set(posterior):
        _warnings.warn(
            "ess_bulk of a particle set is deprecated (it is not ArviZ's bulk ESS); use diagnostics.particle_ess",
            DeprecationWarning,
            stacklevel=2,
        )
        return np.full(len(posterior.features), particle_ess(posterior))
    return np.asarray(bjd.ess_bulk(jnp.asarray(posterior.log_reward_weights)))


def ess_tail(posterior: Posterior, prob: float = 0.9) -> np.ndarray:
    """Tail ESS (F,) of θ at the (1 ∓ prob)/2 quantiles."""
    return np.asarray(bjd.ess_tail(jnp.asarray(posterior.log_reward_weights), prob=prob))


def rhat(posterior: Posterior) -> np.ndarray:
    """Rank-normalised split R-hat (F,); NaN with a single chain too short to split."""
    return np.asarray(bjd.rhat(jnp.asarray(posterior.log_reward_weights)))


def importance_log_weights(posterior: Posterior) -> np.ndarray:
    """The importance weights (C·S,) (normalised, log) a particle set's Pareto k̂ is about: its
    own when weighted; for an SIR set resampled after its last reweighting, the weights that
    reweighting gave (info `log_importance_weights_before_resampling`); else its uniform ones."""
    before = posterior.info.get(BEFORE_RESAMPLING)
    if not is_weighted(posterior) and before is not None and np.size(before) == posterior.num_draws:
        return np.asarray(before, np.float64).reshape(-1)
    return np.asarray(posterior.log_importance_weights, np.float64).reshape(-1)


def psis_khat(log_weights: np.ndarray) -> float:
    """The Pareto k̂ of PSIS (Vehtari et al. 2024) of importance weights given as logs (n,), from
    ArviZ (`psislw`, r_eff = 1): below 0.5 the weights are reliable, above 0.7 not. NaN when no
    tail can be fitted (equal weights, or fewer than 5 non-zero ones)."""
    log_weights = np.asarray(log_weights, np.float64).reshape(-1)
    finite = log_weights[np.isfinite(log_weights)]
    if finite.size < 5 or np.ptp(finite) <= 1e-12:
        return float("nan")
    # psislw takes log likelihoods and smooths the ratios exp(−log likelihood).
    floor = finite.min() - 1e3  # zero weights: far below the rest, never in the fitted tail
    try:
        negated = -np.where(np.isfinite(log_weights), log_weights, floor)
        _, khat = array_stats.psislw(negated, r_eff=1.0)  # type: ignore[no-untyped-call]  # untyped in arviz-stats
    except ValueError:  # "All tail values are the same"
        return float("nan")
    return float(khat)


def pareto_khat(posterior: Posterior) -> float:
    """PSIS Pareto k̂ (ArviZ) of a particle set's importance weights (`importance_log_weights`):
    NaN when they are uniform (an MCMC run, or SMC's equally weighted end)."""
    return psis_khat(importance_log_weights(posterior))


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


class SummaryTable(pd.DataFrame):  # type: ignore[misc]  # pandas ships no type information
    """The summary's DataFrame; reading the column `ess_bulk` of a particle set's table (its name in
    ard-pp <= 0.1) gives `particle_ess` with a DeprecationWarning."""

    @property
    def _constructor(self) -> type[SummaryTable]:
        return SummaryTable

    def __getitem__(self, key):  # type: ignore[no-untyped-def]
        if (
            isinstance(key, str)
            and key == "ess_bulk"
            and "ess_bulk" not in self.columns
            and "particle_ess" in self.columns
        ):
            _warnings.warn(
                "the summary column ess_bulk of a particle set is deprecated; read particle_ess",
                DeprecationWarning,
                stacklevel=2,
            )
            key = "particle_ess"
        return super().__getitem__(key)


def summary(posterior: Posterior, ci_prob: float = 0.9) -> SummaryTable:
    """One row per feature (of θ = log w): mean, sd, an equal-tailed interval, ESS, MCSE.

    The interval's kind and probability are in the column names (`eti90_lb`, `eti90_ub`) and in
    `DataFrame.attrs["interval"]`. MCMC chains get `ess_bulk`, `ess_tail`, `r_hat` and
    `mcse_mean` (the same estimators as ArviZ). Weighted particles (SIR, SMC) get weighted
    moments and quantiles, `particle_ess` (Kish's weight ESS capped by the distinct particles),
    `mcse_mean` = sd / √particle_ess, `weight_ess`, `unique_particles` and `pareto_k` (PSIS k̂ of
    the importance weights, `pareto_khat`: after SIR those of its last reweighting).
    """
    if not 0 < ci_prob < 1:
        raise ValueError(f"ci_prob must be in (0, 1), got {ci_prob}")
    percent = round(ci_prob * 100)
    low, high = f"eti{percent}_lb", f"eti{percent}_ub"
    quantiles = posterior.quantiles([(1 - ci_prob) / 2, (1 + ci_prob) / 2])
    table = SummaryTable(
        {"mean": posterior.mean(), "sd": posterior.sd(), low: quantiles[0], high: quantiles[1]},
        index=pd.Index(posterior.features, name="feature"),
    )
    if is_particle_set(posterior):
        ess = particle_ess(posterior)
        table["particle_ess"] = ess
        table["mcse_mean"] = table["sd"] / np.sqrt(ess)
        table["weight_ess"] = posterior.weight_ess()
        table["unique_particles"] = unique_draws(posterior)
        table["pareto_k"] = pareto_khat(posterior)
    else:
        table["ess_bulk"] = ess_bulk(posterior)
        table["ess_tail"] = ess_tail(posterior, ci_prob)
        table["r_hat"] = rhat(posterior) if posterior.num_chains > 1 else np.nan
        tree = to_datatree(posterior)
        table["mcse_mean"] = az.mcse(tree, var_names=["log_reward_weight"])["log_reward_weight"].values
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
        log_weights = importance_log_weights(posterior)
        finite = log_weights[np.isfinite(log_weights)]
        khat = psis_khat(log_weights)
        if khat > KHAT_LIMIT:
            found.append(f"Pareto k-hat {khat:.2f} > {KHAT_LIMIT}: importance weights are unreliable")
        elif np.isnan(khat) and finite.size > 0 and np.ptp(finite) > 1e-12:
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
