"""The paper's experiment (README, "Does assisted reward design help?"): 2 initial environments, then
proposals answered by the simulated designer; max-info vs difficult vs random, independent and joint
modes, several seeds.

    python -m benchmarks.paper_experiment --preset reduced          # ~30 minutes or less here
    python -m benchmarks.paper_experiment --preset paper            # the paper's sizes
    python -m benchmarks.paper_experiment --preset reduced --planner paper
    python -m benchmarks.paper_experiment --world lavaland --preset reduced --out benchmarks/results/lavaland_reduced

Writes (in --out): runs.json (every iteration; an interrupted run resumes from it), regret.png
(mean and 5–95 % band per method, proxies dashed), edge_case_ratio.png, results.md (final
regrets and one-sided paired tests of max-info against each baseline) and timing.json (seconds per
run and iteration, and the machine). `--report` writes the last four from runs.json as it stands,
running nothing: for a long run still under way, or one recorded elsewhere.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import numpy as np
from scipy import stats

from ard_pp import figures
from ard_pp.env import DEFAULT_WORLD, make_world
from ard_pp.experiment import PRESETS_BY_NAME, ExperimentRecord, RunSpec, run_experiment

from .common import provenance

METHODS = ("max_info", "difficult", "random")
MODES = ("independent", "joint")


def final_regrets(runs: dict, mode: str, acquisition: str) -> dict[int, float]:
    return {
        run["spec"]["seed"]: run["final"]["regret_posterior"]
        for run in runs.values()
        if run["spec"]["mode"] == mode and run["spec"]["acquisition"] == acquisition and "final" in run
    }


def timing(runs: dict) -> dict:
    """Seconds per complete run (the sum of its iterations' proposal, evaluation and update; the
    final evaluation is not timed) and per iteration, over every run."""
    per_run = [sum(row["seconds"] for row in run["iterations"]) for run in runs.values() if run.get("complete")]
    per_iteration = [row["seconds"] for run in runs.values() for row in run["iterations"]]

    def summary(values: list[float]) -> dict:
        if not values:
            return {"count": 0, "total": 0.0}
        return {
            "count": len(values),
            "mean": np.mean(values),
            "min": min(values),
            "max": max(values),
            "total": sum(values),
        }

    return {"complete_runs": summary(per_run), "iterations": summary(per_iteration)}


def recorded_on(runs: dict) -> list[dict]:
    """The machines the complete runs name (runs recorded before the runner stored it name none)."""
    machines = {json.dumps(run["machine"], sort_keys=True) for run in runs.values() if "machine" in run}
    return [json.loads(m) for m in sorted(machines)]


def results_table(runs: dict, preset_name: str, planner: str, world: str = DEFAULT_WORLD) -> str:
    lines = [
        f"World `{world}`, preset `{preset_name}`, planner `{planner}`. "
        "Final relative regret of the posterior on the deploy "
        "sample (mean ± sd over seeds); paired one-sided t-test (and Wilcoxon) that max-info is lower.",
        "",
        "| mode | method | final regret | mean edge-case ratio | p (t) vs max-info | p (Wilcoxon) |",
        "|---|---|---|---|---|---|",
    ]
    for mode in MODES:
        best = final_regrets(runs, mode, "max_info")
        for method in METHODS:
            values = final_regrets(runs, mode, method)
            if not values:
                continue
            ratios = [
                row["edge_case_ratio"]
                for run in runs.values()
                if run["spec"]["mode"] == mode and run["spec"]["acquisition"] == method and "final" in run
                for row in run["iterations"]
            ]
            p_t = p_w = "–"
            seeds = sorted(set(values) & set(best))
            if method != "max_info" and len(seeds) >= 2:
                a = np.array([best[s] for s in seeds])
                b = np.array([values[s] for s in seeds])
                p_t = f"{stats.ttest_rel(a, b, alternative='less').pvalue:.3f}"
                if np.any(a != b):
                    p_w = f"{stats.wilcoxon(a, b, alternative='less').pvalue:.3f}"
            mean, sd = np.mean(list(values.values())), np.std(list(values.values()))
            lines.append(
                f"| {mode} | {method} | {mean:.3f} ± {sd:.3f} (n={len(values)}) | {np.mean(ratios):.2f} "
                f"| {p_t} | {p_w} |"
            )
    return "\n".join(lines) + "\n"


def log_line(message: str) -> None:
    print(message, flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default=DEFAULT_WORLD, help="an installed world (`ard worlds`)")
    parser.add_argument("--preset", default="reduced", choices=sorted(PRESETS_BY_NAME))
    parser.add_argument("--planner", default=None, help="planner preset (default: the preset's)")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--iterations", type=int, default=None)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--modes", default=",".join(MODES))
    parser.add_argument("--out", default="benchmarks/results/paper_experiment")
    parser.add_argument("--fresh", action="store_true", help="start over instead of resuming runs.json")
    parser.add_argument(
        "--report", action="store_true", help="only write the figures, results.md and timing.json from runs.json"
    )
    args = parser.parse_args(argv)

    world = make_world(args.world)
    preset = PRESETS_BY_NAME[args.preset]
    if args.planner:
        preset = dataclasses.replace(preset, planner=args.planner)
    if args.iterations:
        preset = dataclasses.replace(preset, num_iterations=args.iterations)
    modes = args.modes.split(",")
    specs = [
        RunSpec(seed, method, mode)
        for mode in modes
        for seed in range(args.seeds)
        for method in args.methods.split(",")
    ]
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "runs.json")
    started = time.perf_counter()
    if args.report:
        if not os.path.exists(path):
            raise SystemExit(f"--report: no {path} to report on")
        record = ExperimentRecord.load(path)
        if record.world != world.name or record.preset != dataclasses.asdict(preset):
            raise SystemExit(f"--report: {path} holds world {record.world!r}, preset {record.preset['name']!r} sizes")
    else:
        preset.planner_config(world)  # an unknown planner fails before any work
        record = run_experiment(specs, preset, path, resume=not args.fresh, log=log_line, world=world)
    elapsed = time.perf_counter() - started

    title = f"{world.name}, preset {preset.name}"
    figures.plot_regret(record.runs, modes, os.path.join(args.out, "regret.png"), title=title)
    figures.plot_edge_case_ratio(record.runs, modes, os.path.join(args.out, "edge_case_ratio.png"))
    table = results_table(record.runs, preset.name, preset.planner or "default", world.name)
    with open(os.path.join(args.out, "results.md"), "w") as handle:
        handle.write(table)
    with open(os.path.join(args.out, "timing.json"), "w") as handle:
        report = {
            "world": world.name,
            "preset": dataclasses.asdict(preset),
            "seconds": timing(record.runs),
            "seconds_this_invocation": None if args.report else elapsed,
            "runs_recorded_on": recorded_on(record.runs),
            "written_on": provenance(),
        }
        json.dump(report, handle, indent=2, default=float)
        handle.write("\n")
    print(table)
    print(f"{elapsed:.0f} s; wrote {args.out}/regret.png, edge_case_ratio.png, results.md, timing.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
