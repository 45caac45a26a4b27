"""Planning throughput of any world: (weights, environment) pairs per second at a large batch,
against the same world one pair at a time (the baseline, same run). Weights are prior draws, as
the normalisers and the particles of a proposal are; environments come from the candidate set.

    python -m benchmarks.bench_world_planning --world lavaland --batch 32000 --json
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from ard_pp.model import ModelConfig, sample_prior
from ard_pp.plan import plan_trajectories

from .common import add_planner_arguments, emit, executor_from_args, planner_from_args, provenance, world_from_args


def timed(fn, repeats: int) -> tuple[float, float]:
    """(first call's seconds, median of the following `repeats` calls)."""
    started = time.perf_counter()
    fn()
    first = time.perf_counter() - started
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return first, float(np.median(times))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--out", default=None)
    parser.add_argument("--batch", type=int, default=32_000)
    parser.add_argument("--singles", type=int, default=50, help="pairs planned one at a time (the baseline)")
    parser.add_argument("--repeats", type=int, default=3)
    add_planner_arguments(parser)
    args = parser.parse_args()
    world = world_from_args(args)
    planner = planner_from_args(args, world)
    executor = executor_from_args(args)

    rng = np.random.default_rng(0)
    devel = world.devel_tasks()
    tasks = devel[rng.choice(len(devel), args.batch, replace=len(devel) < args.batch)]
    weights = np.exp(np.asarray(sample_prior(jax.random.key(0), args.batch, len(world.features), ModelConfig())))

    first, batched = timed(lambda: plan_trajectories(weights, tasks, planner, world, executor=executor), args.repeats)

    def singles():
        for i in range(args.singles):
            plan_trajectories(weights[i], tasks[i], planner, world, executor=executor)

    first_single, single = timed(singles, 1)
    report = {
        "benchmark": "world_planning",
        "world": world.name,
        "planner": getattr(planner, "name", type(planner).__name__),
        "batch": args.batch,
        "pairs_per_s": args.batch / batched,
        "seconds": batched,
        "compile_s": max(first - batched, 0.0),
        "pairs_per_s_one_at_a_time": args.singles / single,
        "batching_speedup": (args.batch / batched) / (args.singles / single),
        **provenance(),
    }
    emit(
        report,
        args.out,
        args.json,
        lambda: print(
            f"{world.name}: {report['pairs_per_s']:.0f} pairs/s at batch {args.batch} ({batched:.2f} s, compile "
            f"{report['compile_s']:.1f} s); one at a time {report['pairs_per_s_one_at_a_time']:.0f} pairs/s"
        ),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
