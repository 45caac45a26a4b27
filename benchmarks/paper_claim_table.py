"""The table of README section "Does assisted reward design help?", generated from the recorded runs.

Every cell (world × planner × mode × acquisition) comes from a runs.json in benchmarks/results/:
mean final regret of the posterior with its 95 % t interval over seeds, the paired difference
max-info − method with its interval, the one-sided paired t-test that max-info is lower, and the
mean edge-case ratio of the proposals. Only complete runs count.

    python -m benchmarks.paper_claim_table            # print the table
    python -m benchmarks.paper_claim_table --check    # exit 1 if the README's table differs
    python -m benchmarks.paper_claim_table --write    # replace the README's table
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np
from scipy import stats

from . import readme_block

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPT = "benchmarks/paper_claim_table.py"
BEGIN, END = readme_block.markers("paper-claim-table", SCRIPT)
# (label of the experiment, folder under benchmarks/results/)
EXPERIMENTS = (
    ("highway, `paper` planner, preset `paper`", "paper_experiment_paper"),
    ("highway, `paper` planner, preset `reduced`", "paper_experiment_reduced"),
    ("highway, default planner, preset `reduced`", "paper_experiment_reduced_default_planner"),
    ("highway-bounded, default planner, preset `reduced`", "paper_experiment_reduced_bounded"),
)
METHODS = ("max_info", "difficult", "random")
MODES = ("independent", "joint")


def half_width(values: np.ndarray) -> np.ndarray:
    """Half the 95 % t interval of the mean over axis 0 (at least 2 values)."""
    return stats.t.ppf(0.975, len(values) - 1) * np.std(values, axis=0, ddof=1) / np.sqrt(len(values))


def interval(values: np.ndarray) -> str:
    if len(values) < 2:
        return "–"
    half = half_width(values)
    return f"[{np.mean(values) - half:+.3f}, {np.mean(values) + half:+.3f}]"


def rows_of(label: str, runs: dict) -> list[str]:
    rows = []
    for mode in MODES:
        finals = {
            method: {
                r["spec"]["seed"]: r["final"]["regret_posterior"]
                for r in runs.values()
                if r.get("complete") and r["spec"]["mode"] == mode and r["spec"]["acquisition"] == method
            }
            for method in METHODS
        }
        for method in METHODS:
            values = finals[method]
            if not values:
                continue
            regrets = np.array(list(values.values()))
            ratios = [
                row["edge_case_ratio"]
                for r in runs.values()
                if r.get("complete") and r["spec"]["mode"] == mode and r["spec"]["acquisition"] == method
                for row in r["iterations"]
            ]
            difference, p = "–", "–"
            seeds = sorted(set(values) & set(finals["max_info"]))
            if method != "max_info" and len(seeds) >= 2:
                delta = np.array([finals["max_info"][s] - values[s] for s in seeds])
                difference = f"{delta.mean():+.3f} {interval(delta)}"
                p = f"{stats.ttest_1samp(delta, 0.0, alternative='less').pvalue:.3f}"
            rows.append(
                f"| {label} | {mode} | {method} | {len(regrets)} | {regrets.mean():.3f} "
                f"{interval(regrets).replace('+', '')} | {np.mean(ratios):.2f} | {difference} | {p} |"
            )
    return rows


def table() -> str:
    lines = [
        BEGIN,
        "| experiment | mode | method | seeds | final regret (95 % CI) | edge-case ratio "
        "| max-info − method (95 % CI) | p (one-sided) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, folder in EXPERIMENTS:
        path = os.path.join(HERE, "results", folder, "runs.json")
        if not os.path.exists(path):
            continue
        with open(path) as handle:
            lines += rows_of(label, json.load(handle)["runs"])
    return "\n".join(lines + [END])


def readme_table() -> str | None:
    return readme_block.readme_block(BEGIN, END)


if __name__ == "__main__":
    sys.exit(readme_block.main(BEGIN, END, table, __doc__.splitlines()[0], SCRIPT))
