"""The README's highway deployment table, generated from benchmarks/results/deploy_highway/results.json.

Per number of proposals and acquisition: the share of deploy tasks whose deployed plan violates
anything (off-track, speed, comfort, lane, collision, ...) and its relative regret under w*, for
the proxy, the posterior mean, MAP, the worst cases and BROIL (each sample's own optimum as
baseline, the designer baseline, and designer-scaled samples), means over seeds with 95 % t
intervals for three of them (`benchmarks/deploy_experiment.py --world highway`).

    python -m benchmarks.deploy_highway_table [--check | --write]    # print, check or replace the README's block
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

from . import readme_block
from .deploy_table import FIRST_COLUMNS, number, rows_of

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results", "deploy_highway", "results.json")
SCRIPT = "benchmarks/deploy_highway_table.py"
BEGIN, END = readme_block.markers("deploy-highway", SCRIPT)
COLUMNS = (
    *FIRST_COLUMNS,
    ("worst_case_designer", "worst case, designer b"),
    ("mean_scaled", "mean, scaled"),
    ("worst_case_scaled", "worst case, scaled"),
    ("worst_case_stepwise_scaled_designer", "step-wise, scaled, designer b"),
)
WITH_INTERVAL = ("mean", "worst_case", "worst_case_scaled")


def section(results: dict[str, Any], stat: str, title: str, digits: int = 2) -> list[str]:
    """One table of the block: `stat` of the risky set per (proposals, acquisition) row and method."""
    header = "| proposals | acquisition | " + " | ".join(label for _, label in COLUMNS) + " |"
    lines = ["", title, "", header, "|---|---|" + "---|" * len(COLUMNS)]
    for count, acquisition, cell in rows_of(results):
        risky = cell.get("risky", {})
        values = [number(risky.get(k, {}).get(stat), interval=k in WITH_INTERVAL, digits=digits) for k, _ in COLUMNS]
        lines.append(f"| {count} | {acquisition} | " + " | ".join(values) + " |")
    return lines


def caption(results: dict[str, Any]) -> str:
    setup = results["setup"]
    return (
        f"Recorded {results['date']} on a {results['machine']}; {results['seeds']} seeds, {results['mode']} mode, "
        f"preset `{setup['preset']['name']}` on the `{setup['preset']['planner']}` planner, S = {setup['num_samples']} "
        f"posterior samples, {setup['num_risky']} deploy tasks. Means over seeds (95 % t interval for three "
        "methods)."
    )


def table(results: dict[str, Any] | None = None) -> str:
    if results is None:
        with open(RESULTS) as handle:
            results = json.load(handle)
    lines = [BEGIN, caption(results)]
    lines += section(results, "violation_rate", "Share of deploy tasks whose plan violates anything:")
    lines += section(results, "regret", "Relative regret under w*:", digits=3)
    lines.append(END)
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(readme_block.main(BEGIN, END, table, (__doc__ or "").splitlines()[0], SCRIPT))
