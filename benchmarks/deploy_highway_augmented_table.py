"""The README's table of highway deployment with a feature added late, generated from
benchmarks/results/deploy_highway_augmented/results.json (the feature added after 2 proposals) and,
for the before/after table, benchmarks/results/deploy_highway_augmented_after5/ (after 5).

The design loop starts without a feature (by default the cones, `dist_objects`: a designer who
forgot them) and adds it after a number of proposals (`benchmarks/deploy_experiment.py --world
highway --add-feature dist_objects --add-after 2`). Per number of proposals and acquisition: the
share of deploy tasks whose plan violates anything, the share whose plan hits a cone, and the
relative regret under the whole w* (the walks of a session without the feature re-scored with it),
for the same methods as the highway's main table.

    python -m benchmarks.deploy_highway_augmented_table [--check | --write]
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

from . import readme_block
from .deploy_highway_table import COLUMNS, caption, section

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results", "deploy_highway_augmented", "results.json")
# The same loop adding the feature later: until then its sessions are those of RESULTS, so its row at
# RESULTS' add_after is the posterior just before the feature was added.
LATER = os.path.join(HERE, "results", "deploy_highway_augmented_after5", "results.json")
PAIRED = ("mean", "worst_case", "mean_scaled", "worst_case_scaled", "worst_case_stepwise_scaled_designer")
SCRIPT = "benchmarks/deploy_highway_augmented_table.py"
BEGIN, END = readme_block.markers("deploy-highway-augmented", SCRIPT)
VIOLATION_OF = {"dist_objects": ("crash_objects", "hits a cone")}  # the feature -> its violation, in words


def read_json(path: str) -> dict[str, Any]:
    with open(path) as handle:
        data: dict[str, Any] = json.load(handle)
    return data


def same_sessions_until(results: dict[str, Any], later: dict[str, Any], proposals: int) -> None:
    """Refuse a pair of runs whose sessions differ before `proposals`: other sizes, seeds or feature,
    or other environments proposed (compared in their runs.json files)."""
    for key in ("world", "seeds", "acquisitions", "setup", "mode", "add_feature"):
        if results.get(key) != later.get(key):
            raise ValueError(f"the two augmented runs differ in {key!r}: not the same sessions")
    runs = [os.path.join(os.path.dirname(path), "runs.json") for path in (RESULTS, LATER)]
    if all(os.path.exists(path) for path in runs):
        early, late = (read_json(path)["runs"] for path in runs)
        for key, run in early.items():
            other = late[key.replace(f"@{results['add_after']}", f"@{later['add_after']}")]
            tasks = [[row["proposed_task"] for row in r["iterations"][:proposals]] for r in (run, other)]
            if tasks[0] != tasks[1]:
                raise ValueError(f"{key}: the two runs proposed other environments before {proposals} proposals")


def before_and_after(results: dict[str, Any], later: dict[str, Any], violation: str, words: str) -> list[str]:
    """At `results`' add_after proposals: each method's share of tasks with `violation` and its regret
    on the posterior just before the feature is added (`later`'s row) and just after (`results`')."""
    after = results["add_after"]
    same_sessions_until(results, later, after)
    labels = dict(COLUMNS)
    root = os.path.dirname(HERE)
    lines = [
        "",
        f"Just before and just after adding it, at {after} proposals (the same sessions until then:"
        f" the loop of `{os.path.relpath(os.path.dirname(LATER), root)}/` adds it after {later['add_after']});"
        f" share of tasks whose plan {words}, and regret, before → after:",
        "",
        "| acquisition | " + " | ".join(labels[k] for k in PAIRED) + " |",
        "|---|" + "---|" * len(PAIRED),
    ]
    for acquisition in results["acquisitions"]:
        key = f"{acquisition}/{after}"
        without, with_it = later["cells"][key]["risky"], results["cells"][key]["risky"]
        rate = f"violation_rate_{violation}"
        values = [
            f"{without[k][rate]['mean']:.2f} → {with_it[k][rate]['mean']:.2f};"
            f" {without[k]['regret']['mean']:.3f} → {with_it[k]['regret']['mean']:.3f}"
            if rate in without.get(k, {}) and rate in with_it.get(k, {})
            else "–"
            for k in PAIRED
        ]
        lines.append(f"| {acquisition.replace('_', '-')} | " + " | ".join(values) + " |")
    return lines


def table(results: dict[str, Any] | None = None, later: dict[str, Any] | None = None) -> str:
    if results is None:
        with open(RESULTS) as handle:
            results = json.load(handle)
    if later is None and os.path.exists(LATER):
        with open(LATER) as handle:
            later = json.load(handle)
    feature, after = results["add_feature"], results["add_after"]
    lines = [
        BEGIN,
        caption(results) + f" The loop starts without `{feature}` and adds it after {after} proposals: the rows before"
        f" {after} deploy a posterior without it, the row at {after} the posterior just after adding it"
        " (no proxy has weighed it yet), later rows one that proxies have.",
    ]
    lines += section(results, "violation_rate", "Share of deploy tasks whose plan violates anything:")
    if feature in VIOLATION_OF:
        violation, words = VIOLATION_OF[feature]
        lines += section(results, f"violation_rate_{violation}", f"Share of deploy tasks whose plan {words}:")
    lines += section(results, "regret", f"Relative regret under w* (with `{feature}`):", digits=3)
    if feature in VIOLATION_OF and later is not None and later["add_after"] > after:
        lines += before_and_after(results, later, *VIOLATION_OF[feature])
    lines.append(END)
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(readme_block.main(BEGIN, END, table, (__doc__ or "").splitlines()[0], SCRIPT))
