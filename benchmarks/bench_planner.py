"""Planner speed and quality: throughput at batch 1 and 500, compile time, and the shortfall in true
reward against a long multi-start reference solve on a fixed sample of deploy environments.

    python -m benchmarks.bench_planner            # table
    python -m benchmarks.bench_planner --json     # one JSON object (keys describe the default preset)

Every preset in `ard_pp.env.highway.PRESETS` is measured in the same run, so the rows compare fairly on
this shared, noisy machine. The paper's own figures (4 vCPU) are printed beside ours.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

from ard_pp.env.highway import CONTROL_GUESSES, PRESETS, TRUE_WEIGHTS, HighwayWorld
from ard_pp.env.highway import DEFAULT_PLANNER as DEFAULT
from ard_pp.mpc import PlannerConfig
from ard_pp.plan import plan_trajectories

from .common import emit, provenance, with_chunk_sizes

PAPER_FIGURES = {"traj_per_s_single": 2.57, "traj_per_s_batch_500": 157.72, "machine": "4 vCPU (paper)"}
SAMPLE_SEED = 20211108  # fixes the deploy sample: the same tasks in every run


def reference_config(num_steps: int) -> PlannerConfig:
    """The long solve the shortfall is measured against: every start, warm re-plans, many steps."""
    return dataclasses.replace(
        PRESETS["paper"],
        num_steps=num_steps,
        initial_guesses=tuple(CONTROL_GUESSES),
        warm_start=True,
        name=f"reference ({num_steps} steps, multi-start)",
    )


def time_batches(config: PlannerConfig, weights: np.ndarray, tasks: np.ndarray, repeats: int) -> tuple[float, float]:
    """(compile seconds, best steady-state seconds) of planning the whole batch."""
    started = time.perf_counter()
    plan_trajectories(weights, tasks, config)
    first = time.perf_counter() - started
    steady = []
    for _ in range(repeats):
        started = time.perf_counter()
        plan_trajectories(weights, tasks, config)
        steady.append(time.perf_counter() - started)
    best = min(steady)
    return max(first - best, 0.0), best


def time_single(config: PlannerConfig, tasks: np.ndarray, count: int) -> float:
    """Trajectories per second planning one pair per call (bucket 1), after warm-up."""
    plan_trajectories(TRUE_WEIGHTS, tasks[0], config)
    started = time.perf_counter()
    for i in range(count):
        plan_trajectories(TRUE_WEIGHTS, tasks[i % len(tasks)], config)
    return count / (time.perf_counter() - started)


def measure(config: PlannerConfig, args, tasks_speed, tasks_quality, reference_rewards) -> dict:
    batch = len(tasks_speed)
    weights = np.tile(TRUE_WEIGHTS, (batch, 1))
    compile_s, steady_s = time_batches(config, weights, tasks_speed, args.repeats)
    quality = plan_trajectories(np.tile(TRUE_WEIGHTS, (len(tasks_quality), 1)), tasks_quality, config)
    shortfall = reference_rewards - quality.rewards(TRUE_WEIGHTS)
    return {
        "preset": config.name,
        "traj_per_s": batch / steady_s,
        "traj_per_s_single": time_single(config, tasks_quality, args.single_count),
        "compile_s": compile_s,
        "steady_s_batch": steady_s,
        "shortfall_mean": float(np.mean(shortfall)),
        "shortfall_p95": float(np.percentile(shortfall, 95)),
        "shortfall_max": float(np.max(shortfall)),
        "fraction_beating_reference": float(np.mean(shortfall < -1e-3)),
        "settings": {
            "num_steps": config.num_steps,
            "replan_num_steps": config.replan_num_steps or config.num_steps,
            "starts": 1 + len(config.initial_guesses),
            "warm_start": config.warm_start,
        },
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument("--batch", type=int, default=500)
    parser.add_argument("--num-tasks", type=int, default=200, help="deploy environments in the quality sample")
    parser.add_argument("--reference-steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--single-count", type=int, default=20)
    parser.add_argument("--presets", default=",".join(PRESETS), help="comma-separated names from PRESETS")
    parser.add_argument("--out", default=None, help="also write the JSON to this file")
    parser.add_argument("--chunk-sizes", default=None, help="comma-separated buckets for every preset (GPU: large)")
    args = parser.parse_args()

    world = HighwayWorld()
    deploy = world.deploy_tasks()
    rng = np.random.default_rng(SAMPLE_SEED)
    tasks_quality = deploy[rng.choice(len(deploy), args.num_tasks, replace=False)]
    tasks_speed = deploy[rng.choice(len(deploy), args.batch, replace=False)]

    reference = with_chunk_sizes(reference_config(args.reference_steps), args.chunk_sizes)
    started = time.perf_counter()
    reference_rewards = plan_trajectories(
        np.tile(TRUE_WEIGHTS, (len(tasks_quality), 1)), tasks_quality, reference
    ).rewards(TRUE_WEIGHTS)
    reference_s = time.perf_counter() - started

    rows = []
    for name in args.presets.split(","):
        if name not in PRESETS:
            parser.error(f"unknown preset {name!r}; known: {sorted(PRESETS)}")
        print(f"measuring preset {name!r} ...", file=sys.stderr, flush=True)
        config = with_chunk_sizes(PRESETS[name], args.chunk_sizes)
        rows.append(measure(config, args, tasks_speed, tasks_quality, reference_rewards))

    default_row = next((row for row in rows if row["preset"] == DEFAULT.name), rows[0])
    report = {
        "benchmark": "planner",
        "default_preset": DEFAULT.name,
        **{
            k: default_row[k]
            for k in ("traj_per_s", "traj_per_s_single", "compile_s", "shortfall_mean", "shortfall_p95")
        },
        "presets": rows,
        "paper": PAPER_FIGURES,
        "speedup_vs_paper_batch": default_row["traj_per_s"] / PAPER_FIGURES["traj_per_s_batch_500"],
        "reference": {
            "name": reference.name,
            "seconds": reference_s,
            "mean_true_reward": float(reference_rewards.mean()),
        },
        "shapes": {"batch": args.batch, "quality_tasks": args.num_tasks, "horizon": world.horizon},
        **provenance(),
    }

    def table() -> None:
        print(
            f"{'preset':<14} {'traj/s @' + str(args.batch):>12} {'traj/s @1':>10} {'compile s':>10} "
            f"{'shortfall mean':>15} {'p95':>8}"
        )
        for row in rows:
            print(
                f"{row['preset']:<14} {row['traj_per_s']:>12.0f} {row['traj_per_s_single']:>10.1f} "
                f"{row['compile_s']:>10.1f} {row['shortfall_mean']:>15.3f} {row['shortfall_p95']:>8.3f}"
            )
        print(
            f"paper (4 vCPU): {PAPER_FIGURES['traj_per_s_batch_500']} traj/s @500, "
            f"{PAPER_FIGURES['traj_per_s_single']} traj/s @1"
        )

    emit(report, args.out, args.json, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
