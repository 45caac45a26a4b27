"""The README's table of highway deployment with a feature added late, generated from
benchmarks/results/deploy_highway_augmented/results.json.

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


def before_and_after(results: dict[str, Any], later: dict[str, Any], violation: str, words: str) -> list[str]:
    """At `results`' add_after proposals: each method's share of tasks with `violation` and its regret
    on the posterior just before the feature is added (`later`'s row) and just after (`results`')."""
    after = results["add_after"]
    labels = dict(COLUMNS)
    lines = [
        "",
        f"Just before and just after adding it, at {after} proposals (the same sessions until then:"
        f" the loop of `{os.path.relpath(LATER, HERE)}` adds it after {later['add_after']}); share of"
        f" tasks whose plan {words}, and regret, before → after:",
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
