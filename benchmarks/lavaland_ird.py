"""The IRD story on Lavaland, measured: proxies tuned on the two lava-free initial maps, then
max-info vs random vs difficult proposals answered by the simulated designer, in both modes.

For every run it reports the final relative regret of the posterior, how often a proposed map has
lava within two cells (Manhattan) of the path the designer's current proxy takes on it, and the
posterior's sd of log w_lava over the iterations (the uncertainty about the feature the designer
never saw). The runs resume from runs.json like the paper experiment.

    python -m benchmarks.lavaland_ird --seeds 10 --out benchmarks/results/lavaland_ird
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from collections import defaultdict

import numpy as np
from matplotlib.figure import Figure
from scipy import stats

from ard_pp import figures
from ard_pp.env import make_world
from ard_pp.env.lavaland import lava_near_path
from ard_pp.experiment import PRESETS_BY_NAME, RunSpec, run_experiment
from ard_pp.plan import plan_trajectories

METHODS = ("max_info", "random", "difficult")
MODES = ("independent", "joint")


def proposal_lava_flags(runs: dict, world) -> dict[str, list[bool]]:
    """run key -> per iteration: lava within 2 cells of the current proxy's path on the proposed map."""
    rows = [(key, row) for key, run in runs.items() for row in run["iterations"]]
    if not rows:
        return {}
    tasks = np.array([row["proposed_task"] for _, row in rows], np.float32)
    proxies = np.array([row["proxy"] for _, row in rows], np.float32)
    plans = plan_trajectories(proxies, tasks, None, world)
    near = lava_near_path(tasks, plans.states)
    flags: dict[str, list[bool]] = defaultdict(list)
    for (key, _), flag in zip(rows, near):
        flags[key].append(bool(flag))
    return dict(flags)


def lava_sd_series(run: dict, lava_index: int) -> list[float]:
    """sd of log w_lava before each proposal, then after the last update."""
    series = [row["posterior_sd_log_weights"][lava_index] for row in run["iterations"]]
    return series + ([run["final"]["posterior_sd_log_weights"][lava_index]] if "final" in run else [])


def interval(values: np.ndarray) -> tuple[float, float]:
    """The 95 % t interval of a mean."""
    if len(values) < 2:
        return float("nan"), float("nan")
    half = stats.t.ppf(0.975, len(values) - 1) * np.std(values, ddof=1) / np.sqrt(len(values))
    return float(np.mean(values) - half), float(np.mean(values) + half)


def summarise(runs: dict, world) -> dict:
    lava_index = world.features.index("lava")
    flags = proposal_lava_flags(runs, world)
    cells = {}
    for mode in MODES:
        finals = {
            method: {
                r["spec"]["seed"]: r["final"]["regret_posterior"]
                for r in runs.values()
                if r["spec"]["mode"] == mode and r["spec"]["acquisition"] == method and r.get("complete")
            }
            for method in METHODS
        }
        for method in METHODS:
            keys = [k for k, r in runs.items() if r["spec"]["mode"] == mode and r["spec"]["acquisition"] == method]
            complete = [k for k in keys if runs[k].get("complete")]
            if not complete:
                continue
            regrets = np.array([runs[k]["final"]["regret_posterior"] for k in complete])
            near = [flag for k in complete for flag in flags.get(k, [])]
            sds = np.array([lava_sd_series(runs[k], lava_index) for k in complete])
            cell = {
                "runs": len(complete),
                "final_regret_mean": float(regrets.mean()),
                "final_regret_ci95": interval(regrets),
                "proposals_with_lava_near_proxy_path": float(np.mean(near)) if near else float("nan"),
                "lava_sd_by_iteration": sds.mean(axis=0).tolist(),
                "edge_case_ratio_mean": float(
                    np.mean([row["edge_case_ratio"] for k in complete for row in runs[k]["iterations"]])
                ),
            }
            if method != "max_info":
                seeds = sorted(set(finals[method]) & set(finals["max_info"]))
                if len(seeds) >= 2:
                    difference = np.array([finals["max_info"][s] - finals[method][s] for s in seeds])
                    cell["paired_difference_vs_max_info"] = float(difference.mean())
                    cell["paired_difference_ci95"] = interval(difference)
                    cell["p_one_sided_max_info_lower"] = float(
                        stats.ttest_1samp(difference, 0.0, alternative="less").pvalue
                    )
            cells[f"{mode}/{method}"] = cell
    return cells


def table(cells: dict, preset: str, seeds: int) -> str:
    lines = [
        f"Lavaland, preset `{preset}`, {seeds} seeds per cell. Final relative regret of the posterior on the "
        "deploy sample (mean, 95 % CI); share of proposed maps with lava within 2 cells of the current proxy's "
        "path; sd of log w_lava before the first proposal → after the last update; paired max-info − method "
        "difference of final regret (95 % CI) and the one-sided paired t-test that max-info is lower.",
        "",
        "| mode | method | final regret | lava near proxy path | sd(log w_lava) | edge-case ratio | Δ vs max-info "
        "| p |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, cell in cells.items():
        mode, method = key.split("/")
        low, high = cell["final_regret_ci95"]
        sd = cell["lava_sd_by_iteration"]
        difference, p = "–", "–"
        if "paired_difference_vs_max_info" in cell:
            d_low, d_high = cell["paired_difference_ci95"]
            difference = f"{cell['paired_difference_vs_max_info']:+.3f} [{d_low:+.3f}, {d_high:+.3f}]"
            p = f"{cell['p_one_sided_max_info_lower']:.3f}"
        lines.append(
            f"| {mode} | {method} | {cell['final_regret_mean']:.3f} [{low:.3f}, {high:.3f}] "
            f"| {cell['proposals_with_lava_near_proxy_path']:.2f} | {sd[0]:.2f} → {sd[-1]:.2f} "
            f"| {cell['edge_case_ratio_mean']:.2f} | {difference} | {p} |"
        )
    return "\n".join(lines) + "\n"


def plot_lava_sd(cells: dict, path: str) -> None:
    fig = Figure(figsize=(11, 3.8))
    axes = fig.subplots(1, len(MODES), squeeze=False)[0]
    for ax, mode in zip(axes, MODES):
        for method in METHODS:
            cell = cells.get(f"{mode}/{method}")
            if cell:
                sd = cell["lava_sd_by_iteration"]
                ax.plot(np.arange(len(sd)), sd, "-o", ms=3, color=figures.COLOURS.get(method), label=method)
        ax.set_title(f"{mode} mode")
        ax.set_xlabel("iteration (0: after the two lava-free maps)")
        ax.set_ylabel("posterior sd of log w_lava (mean over seeds)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="ird", choices=sorted(PRESETS_BY_NAME))
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--iterations", type=int, default=None)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--modes", default=",".join(MODES))
    parser.add_argument("--out", default="benchmarks/results/lavaland_ird")
    parser.add_argument("--fresh", action="store_true", help="start over instead of resuming runs.json")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    args = parser.parse_args()

    world = make_world("lavaland")
    preset = PRESETS_BY_NAME[args.preset]
    if args.iterations:
        preset = dataclasses.replace(preset, num_iterations=args.iterations)
    modes, methods = args.modes.split(","), args.methods.split(",")
    specs = [RunSpec(seed, method, mode) for mode in modes for seed in range(args.seeds) for method in methods]
    os.makedirs(args.out, exist_ok=True)
    started = time.perf_counter()
    record = run_experiment(
        specs, preset, os.path.join(args.out, "runs.json"), resume=not args.fresh, log=lambda m: print(m, flush=True),
        world=world,
    )  # fmt: skip
    elapsed = time.perf_counter() - started
    cells = summarise(record.runs, world)
    summary = {"benchmark": "lavaland_ird", "preset": dataclasses.asdict(preset), "seeds": args.seeds,
               "seconds_this_invocation": elapsed, "cells": cells, "date": time.strftime("%Y-%m-%d")}  # fmt: skip
    with open(os.path.join(args.out, "results.json"), "w") as handle:
        json.dump(summary, handle, indent=2)
    text = table(cells, preset.name, args.seeds)
    with open(os.path.join(args.out, "results.md"), "w") as handle:
        handle.write(text)
    figures.plot_regret(record.runs, modes, os.path.join(args.out, "regret.png"), title="Lavaland")
    figures.plot_edge_case_ratio(record.runs, modes, os.path.join(args.out, "edge_case_ratio.png"))
    plot_lava_sd(cells, os.path.join(args.out, "lava_sd.png"))
    for method in methods:
        key = f"{modes[0]}/{method}/seed0"
        if key in record.runs:
            figures.plot_proposals(
                record.runs[key], None, os.path.join(args.out, f"proposals_{method}.png"), max_rows=6, world=world
            )
    print(json.dumps(summary, indent=2) if args.json else text)
    print(f"{elapsed:.0f} s; wrote {args.out}/results.md, results.json, runs.json and the figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
