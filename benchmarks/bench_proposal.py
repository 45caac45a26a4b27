"""Wall time of one max-info proposal step at the paper's sizes (N_p = 500, N_cand = 64), beside the
paper's 4 minutes on 4 vCPU. The posterior is a real one: SIR after the simulated designer's proxies
on the world's initial environments (K normalisers).

    python -m benchmarks.bench_proposal --json
    python -m benchmarks.bench_proposal --world lavaland --json
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from ard_pp import design
from ard_pp.acquire import AcquisitionConfig
from ard_pp.model import ModelConfig

from .common import add_planner_arguments, emit, executor_from_args, planner_from_args, provenance, world_from_args

PAPER_SECONDS = 240.0  # "4 minutes on 4 vCPU"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--particles", type=int, default=500)
    parser.add_argument("--candidates", type=int, default=64)
    parser.add_argument("--normalisers", type=int, default=3000)
    parser.add_argument("--entropy", default="histogram", choices=["histogram", "weights"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", default=None)
    add_planner_arguments(parser)
    args = parser.parse_args()
    world = world_from_args(args)
    planner = planner_from_args(args, world)
    executor = executor_from_args(args)

    config = design.DesignConfig(
        world=world,
        model=ModelConfig(num_normalisers=args.normalisers),
        planner=planner,
        acquisition=AcquisitionConfig(
            num_candidates=args.candidates, num_particles=args.particles, entropy=args.entropy
        ),
    )
    session = design.start_session(config, seed=0)
    for task in world.initial_tasks():
        session = design.simulated_update(session, task[None], executor=executor)

    started = time.perf_counter()
    design.propose(session, "max_info", seed=0, executor=executor)
    first = time.perf_counter() - started
    times = []
    for repeat in range(args.repeats):
        started = time.perf_counter()
        proposal = design.propose(session, "max_info", seed=repeat + 1, executor=executor)
        times.append(time.perf_counter() - started)
    seconds = float(np.median(times))
    distinct = int(len(np.unique(session.posterior.resample(jax.random.key(0), args.particles), axis=0)))
    report = {
        "benchmark": "proposal",
        "world": world.name,
        "distinct_particles": distinct,
        "seconds": seconds,
        "seconds_all": times,
        "compile_s": max(first - seconds, 0.0),
        "num_particles": args.particles,
        "num_candidates": args.candidates,
        "num_plans": args.particles * args.candidates,
        "entropy": args.entropy,
        "planner": planner.name,
        "executor": args.executor,
        "paper_seconds": PAPER_SECONDS,
        "speedup_vs_paper": PAPER_SECONDS / seconds,
        "best_score": float(proposal.scores[0]),
        **provenance(),
    }
    emit(
        report,
        args.out,
        args.json,
        lambda: print(
            f"{world.name}: one proposal step (N_p={args.particles}, N_cand={args.candidates}): "
            f"{seconds:.2f} s steady state, "
            f"{report['compile_s']:.1f} s compile; paper: {PAPER_SECONDS:.0f} s on 4 vCPU "
            f"({report['speedup_vs_paper']:.0f}x)"
        ),
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
