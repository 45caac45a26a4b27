"""The README's deployment table, generated from benchmarks/results/deploy_lavaland/results.json.

Per number of proposals and acquisition: the share of deploy paths entering lava (mean over seeds,
95 % t interval for the mean and the two worst cases) and the relative regret under w* on the lava maps
and on the lava-free maps, for the proxy, the posterior mean, MAP, the worst cases and BROIL (with
each sample's own optimum as baseline, with the designer baseline, and over designer-scaled samples);
then the issue's goal per risk-averse method (`benchmarks/deploy_experiment.py`, `goal`). The other
investigation rows (unit-sum samples, BROIL's whole λ sweep) are in results.md beside results.json.

    python -m benchmarks.deploy_table            # print the block
    python -m benchmarks.deploy_table --check    # exit 1 if the README's block differs
    python -m benchmarks.deploy_table --write    # replace the README's block
"""

from __future__ import annotations

import json
import math
import os
import sys
from typing import Any

from . import readme_block

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results", "deploy_lavaland", "results.json")
SCRIPT = "benchmarks/deploy_table.py"
BEGIN, END = readme_block.markers("deploy-lavaland", SCRIPT)
# (method key, column label), in the table's order: the methods every world's table shows first
FIRST_COLUMNS = (
    ("proxy", "proxy"),
    ("mean", "mean"),
    ("map", "MAP"),
    ("worst_case", "worst case"),
    ("worst_case_stepwise", "step-wise"),
    ("broil_0.00", "BROIL λ=0"),
)
COLUMNS = (
    *FIRST_COLUMNS,
    ("worst_case_designer", "worst case, designer b"),
    ("worst_case_stepwise_designer", "step-wise, designer b"),
    ("mean_scaled", "mean, scaled"),
    ("worst_case_scaled", "worst case, scaled"),
    ("worst_case_stepwise_scaled_designer", "step-wise, scaled, designer b"),
    ("broil_0.50_scaled_designer", "BROIL λ=0.5, scaled, designer b"),
)
WITH_INTERVAL = ("mean", "worst_case", "worst_case_designer", "worst_case_stepwise_scaled_designer")
# The goal's risk-averse methods per baseline: each sample's own optimum, the designer's behaviour.
GOAL_METHODS = {
    "optimum": ("worst_case", "worst_case_stepwise", "broil_0.00", "broil_0.25", "broil_0.50", "broil_0.75"),
    "designer": ("worst_case_designer", "worst_case_stepwise_designer", "broil_0.00_designer", "broil_0.50_designer"),
    "scaled": (
        "worst_case_scaled", "worst_case_scaled_designer", "worst_case_stepwise_scaled_designer",
        "broil_0.00_scaled_designer", "broil_0.50_scaled_designer",
    ),
}  # fmt: skip
# The method the regret-cost line reports: the one that halves the mean's lava entry in every cell.
COST_METHOD = "worst_case_stepwise_scaled_designer"
COST_LABEL = "step-wise worst case over scaled samples against the designer baseline"
PAIRED = (
    ("worst_case", "worst case − mean"),
    ("worst_case_stepwise_scaled_designer", "step-wise, scaled, designer b − mean"),
)


def number(stat: dict[str, Any] | None, interval: bool = False, digits: int = 2) -> str:
    if stat is None:
        return "–"
    text = f"{stat['mean']:.{digits}f}"
    low, high = stat["ci95"]
    if interval and math.isfinite(low):
        text += f" [{low:.{digits}f}, {high:.{digits}f}]"
    return text


def rows_of(results: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    """(proposals, acquisition label, cell) in the table's order; 0 proposals once (one posterior)."""
    rows = []
    for count in results["proposals"]:
        for acquisition in results["acquisitions"] if count else results["acquisitions"][:1]:
            cell = results["cells"].get(f"{acquisition}/{count}")
            if cell is not None:
                rows.append((str(count), acquisition.replace("_", "-") if count else "–", cell))
    return rows


def table(results: dict[str, Any] | None = None) -> str:
    if results is None:
        with open(RESULTS) as handle:
            results = json.load(handle)
    setup = results["setup"]
    header = "| proposals | acquisition | " + " | ".join(label for _, label in COLUMNS) + " |"
    rule = "|---|---|" + "---|" * len(COLUMNS)
    paired_header = header.removesuffix(" |") + "".join(f" | {label} (paired)" for _, label in PAIRED) + " |"
    lines = [
        BEGIN,
        f"Recorded {results['date']} on a {results['machine']}; {results['seeds']} seeds, {results['mode']} mode, "
        f"S = {setup['num_samples']} posterior samples, {setup['num_risky']} deploy maps with lava on the way, "
        f"{setup['num_free']} lava-free deploy maps, BROIL α = {results['cvar_alpha']}. Means over seeds "
        "(95 % t interval for the mean and three of the worst cases). \"Designer b\": each sample's return "
        "relative to that of the behaviour the designer approved; \"scaled\": each sample divided by the size of "
        "that return (`DeployObjective(scale=\"designer\")`).",
        "",
        "Share of deploy paths entering lava (maps with lava):",
        "",
        paired_header,
        rule + "---|" * len(PAIRED),
    ]
    for count, acquisition, cell in rows_of(results):
        risky = cell.get("risky", {})
        values = [number(risky.get(k, {}).get("violation_rate"), interval=k in WITH_INTERVAL) for k, _ in COLUMNS]
        for name, _ in PAIRED:
            difference = risky.get(name, {}).get("paired_vs_mean", {}).get("violation_rate")
            values.append("–" if difference is None else number(difference, interval=True))
        lines.append(f"| {count} | {acquisition} | " + " | ".join(values) + " |")
    lines += ["", "Relative regret under w*, maps with lava / lava-free maps:", "", header, rule]
    for count, acquisition, cell in rows_of(results):
        risky, free = cell.get("risky", {}), cell.get("free", {})
        values = [
            f"{number(risky.get(k, {}).get('regret'), digits=3)} / {number(free.get(k, {}).get('regret'), digits=3)}"
            for k, _ in COLUMNS
        ]
        lines.append(f"| {count} | {acquisition} | " + " | ".join(values) + " |")
    lines += [
        "",
        "Goal (a risk-averse method – worst case, step-wise, BROIL λ < 1 – enters lava at most half as often as "
        "the mean at the same number of proposals, at a regret cost on the lava-free maps of at most 10 % of the "
        f"mean's): {goal_text(results, 'optimum')}; with the designer baseline (worst case, step-wise, BROIL "
        f"λ ∈ {{0, 0.5}}): {goal_text(results, 'designer')}; over designer-scaled samples (worst case against "
        f"each sample's optimum; worst case, step-wise, BROIL λ ∈ {{0, 0.5}} against the designer baseline): "
        f"{goal_text(results, 'scaled')}.",
        "",
        f"Regret cost of the {COST_LABEL} on the lava-free maps, relative to the mean's regret there (paired "
        f"over seeds, 95 % t interval): {regret_cost_text(results, COST_METHOD)}.",
        END,
    ]
    return "\n".join(lines)


def regret_cost_text(results: dict[str, Any], method: str) -> str:
    """Per (proposals, acquisition): the method's lava-free regret over the mean's, minus 1, with the
    paired interval of the difference divided by the mean's regret (the goal's bound is +10 %)."""
    parts = []
    for count, acquisition, cell in rows_of(results):
        free = cell.get("free", {})
        if method not in free or "mean" not in free:
            continue
        base = free["mean"]["regret"]["mean"]
        paired = free[method]["paired_vs_mean"]["regret"]
        if base <= 0:
            continue
        low, high = (bound / base for bound in paired["ci95"])
        where = f"{count} proposals" + (f", {acquisition}" if count != "0" else "")
        interval = f" [{100 * low:+.0f} %, {100 * high:+.0f} %]" if math.isfinite(low) else ""
        parts.append(f"{where} {100 * paired['mean'] / base:+.0f} %{interval}")
    return "; ".join(parts) if parts else "not measured"


def goal_text(results: dict[str, Any], baseline: str) -> str:
    """How many decided (proposals, acquisition, method) cells of `baseline`'s methods meet the goal."""
    first = results["acquisitions"][0]  # after 0 proposals every acquisition has the same posterior: once
    verdicts = {
        key: v
        for key, v in results["goal"].items()
        if key.rsplit("/", 1)[1] in GOAL_METHODS[baseline] and (key.split("/")[1] != "0" or key.split("/")[0] == first)
    }
    decided = {key: v for key, v in verdicts.items() if v["met"] is not None}
    if not decided:
        return "not measured"
    met = sorted(key for key, v in decided.items() if v["met"])
    halved = sorted(key for key, v in decided.items() if v["halves_violations"])
    ratios = [v["rate_ratio"] for v in decided.values()]
    return (
        f"met in {len(met)} of {len(decided)} (proposals, acquisition, method) cells"
        + (f" ({', '.join(met)})" if met else "")
        + f", the lava-entry rate halved in {len(halved)}"
        + f", risk-averse / mean lava-entry rate {min(ratios):.2f} – {max(ratios):.2f}"
    )


if __name__ == "__main__":
    sys.exit(readme_block.main(BEGIN, END, table, (__doc__ or "").splitlines()[0], SCRIPT))
