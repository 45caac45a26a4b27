"""How often the true reward's best behaviour turns back, on `highway` and on `highway-bounded`.

For each world, w* is planned on a fixed sample of deploy environments with the long reference solve of
bench_planner.py (every start, warm re-plans, 3000 steps) and with the default planner. A
trajectory *turns back* when the ego car moves backwards along the road at some step (y falls: a
U-turn or reversing); it *U-turns* when its heading leaves (0, π) at some state. The default
planner's shortfall against the reference is reported too.

    python -m benchmarks.bench_reversals --json --out benchmarks/results/bench_reversals.json
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from ard_pp.env import make_world, true_weight_vector
from ard_pp.plan import plan_trajectories

from .bench_planner import SAMPLE_SEED, reference_config
from .common import emit

WORLDS = ("highway", "highway-bounded")


def shares(states: np.ndarray) -> dict[str, float]:
    """Shares of trajectories (B, H + 1, 4) that turn back and that U-turn."""
    turns_back = np.any(np.diff(states[:, :, 1], axis=1) < -1e-6, axis=1)
    u_turns = np.any((states[:, :, 2] <= 0) | (states[:, :, 2] >= np.pi), axis=1)
    return {"turns_back": float(np.mean(turns_back)), "u_turn": float(np.mean(u_turns))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--out", default=None)
    parser.add_argument("--num-tasks", type=int, default=200)
    parser.add_argument("--reference-steps", type=int, default=3000)
    args = parser.parse_args()

    rows = {}
    for name in WORLDS:
        world = make_world(name)
        deploy = world.deploy_tasks()
        tasks = deploy[np.random.default_rng(SAMPLE_SEED).choice(len(deploy), args.num_tasks, replace=False)]
        weights = np.tile(true_weight_vector(world), (len(tasks), 1))
        started = time.perf_counter()
        reference = plan_trajectories(weights, tasks, reference_config(args.reference_steps), world)
        seconds = time.perf_counter() - started
        default = plan_trajectories(weights, tasks, None, world)
        shortfall = reference.rewards(weights[0]) - default.rewards(weights[0])
        rows[name] = {
            "reference": shares(reference.states),
            "default_planner": shares(default.states),
            "reference_mean_true_reward": float(reference.rewards(weights[0]).mean()),
            "default_shortfall_mean": float(shortfall.mean()),
            "default_shortfall_p95": float(np.percentile(shortfall, 95)),
            "reference_violations": {k: float(np.mean(v)) for k, v in reference.violations.items()},
            "reference_seconds": seconds,
        }
    date = time.strftime("%Y-%m-%d")
    report = {"benchmark": "reversals", "num_tasks": args.num_tasks, "worlds": rows, "date": date}

    def table() -> None:
        print(f"{'world':<17} {'ref. turns back':>15} {'ref. U-turn':>11} {'default turns back':>18} {'shortfall':>9}")
        for name, row in rows.items():
            print(
                f"{name:<17} {row['reference']['turns_back']:>15.2f} {row['reference']['u_turn']:>11.2f} "
                f"{row['default_planner']['turns_back']:>18.2f} {row['default_shortfall_mean']:>9.3f}"
            )

    emit(report, args.out, args.json, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
