"""A posterior's summary as the wire carries it: per-feature rows and the diagnostics' warnings.

Its own module so that the computing process (`ard_pp_service.compute_process`) computes it beside
the update, off the server's threads (the diagnostics take 4-18 ms of Python a summary).
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np

from ard_pp import diagnostics
from ard_pp.infer import Posterior


class FeatureRow(TypedDict):
    """One feature's posterior summary: the fields of a pb.FeatureSummary."""

    feature: str
    mean: float
    sd: float
    interval_low: float
    interval_high: float
    ess: float
    rhat: float
    weight_mean: float


# (rows, warnings) of one posterior.
Summary = tuple[list[FeatureRow], list[str]]


def summary_rows(posterior: Posterior) -> Summary:
    """Per-feature summary rows and warnings for the wire."""
    table = diagnostics.summary(posterior, ci_prob=0.9)
    draws, p = posterior.flat()
    weight_means = p @ np.exp(draws)
    rows: list[FeatureRow] = []
    for i, feature in enumerate(posterior.features):
        row = table.loc[feature]
        rows.append(
            {
                "feature": feature,
                "mean": float(row["mean"]),
                "sd": float(row["sd"]),
                "interval_low": float(row["eti90_lb"]),
                "interval_high": float(row["eti90_ub"]),
                # Particle sets: their particle ESS, and no R-hat (NaN).
                "ess": float(row["particle_ess"] if "particle_ess" in table.columns else row["ess_bulk"]),
                "rhat": float(row["r_hat"]) if "r_hat" in table.columns else float("nan"),
                "weight_mean": float(weight_means[i]),
            }
        )
    return rows, diagnostics.warnings(posterior)
