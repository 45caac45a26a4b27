"""What a remote world costs: Lavaland planned in-process, by the same Python world served over
loopback (`ard world serve`), and by the JavaScript Lavaland (clients/node/lavaland_world.js).

Measures planning pairs/s on a batch of explicit (weights, map) pairs, and one max-info proposal at
N_p = 500 x N_cand = 64 (the cross product travels as 500 weight vectors and 64 map indices) on
the same posterior through each world. Rounds alternate between the worlds, so the machine's noise
falls on all of them alike. The remote overhead per proposal is (remote - in-process) / in-process.

    python -m benchmarks.bench_remote_world --json --out benchmarks/results/bench_remote_world.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from ard_pp import design
from ard_pp.acquire import AcquisitionConfig
from ard_pp.env import make_world
from ard_pp.model import ModelConfig
from ard_pp.plan import plan_trajectories
from ard_pp_service.launcher import RunningServer, start_process, start_world_server
from ard_pp_service.remote_world import RemoteWorld

from .common import emit, provenance

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def start_worlds() -> list[RunningServer]:
    python_world = start_world_server("lavaland")
    node = [
        "node",
        os.path.join(ROOT, "clients", "node", "lavaland_world.js"),
        "--port",
        "0",
    ]
    process, address, output = start_process(node, what="JavaScript Lavaland")
    return [python_world, RunningServer(process, address, "", node, output)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--pairs", type=int, default=32_000, help="batch size of the planning measurement")
    parser.add_argument("--particles", type=int, default=500)
    parser.add_argument("--candidates", type=int, default=64)
    parser.add_argument("--normalisers", type=int, default=3000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()

    servers = start_worlds()
    try:
        local = make_world("lavaland")
        worlds = {
            "in_process": local,
            "python_loopback": RemoteWorld.connect(servers[0].address),
            "javascript": RemoteWorld.connect(servers[1].address),
        }
        rng = np.random.default_rng(0)
        weights = np.exp(rng.uniform(-3, 3, (args.pairs, len(local.features)))).astype(np.float32)
        maps = local.devel_tasks()[rng.integers(0, len(local.devel_tasks()), args.pairs)]

        sessions = {}
        for name, world in worlds.items():
            world.devel_tasks()  # fetch the candidate set once (remote: paged, cached, indexed)
            config = design.DesignConfig(
                world=world,
                model=ModelConfig(num_normalisers=args.normalisers),
                acquisition=AcquisitionConfig(num_candidates=args.candidates, num_particles=args.particles),
            )
            session = design.start_session(config, seed=0)
            for task in world.initial_tasks():
                session = design.simulated_update(session, task[None])
            sessions[name] = session
            plan_trajectories(weights[:2048], maps[:2048], None, world)  # warm: compile, connect
            design.propose(session, "max_info", seed=0)

        planning = {name: [] for name in worlds}
        proposal = {name: [] for name in worlds}
        for round_index in range(args.rounds):
            for name, world in worlds.items():
                started = time.perf_counter()
                plan_trajectories(weights, maps, None, world)
                planning[name].append(time.perf_counter() - started)
                started = time.perf_counter()
                proposed = design.propose(sessions[name], "max_info", seed=round_index + 1)
                proposal[name].append(time.perf_counter() - started)
                print(f"round {round_index + 1}: {name} best score {proposed.scores[0]:.6f}", file=sys.stderr)
    finally:
        for server in servers:
            server.stop()

    plan_s = {name: float(np.median(t)) for name, t in planning.items()}
    propose_s = {name: float(np.median(t)) for name, t in proposal.items()}
    base = propose_s["in_process"]
    report = {
        "benchmark": "remote_world",
        "world": "lavaland",
        "pairs": args.pairs,
        "planning_pairs_per_s": {name: args.pairs / s for name, s in plan_s.items()},
        "planning_seconds": planning,
        "proposal_seconds": propose_s,
        "proposal_seconds_all": proposal,
        "remote_overhead_per_proposal": {
            name: (s - base) / base for name, s in propose_s.items() if name != "in_process"
        },
        "num_particles": args.particles,
        "num_candidates": args.candidates,
        **provenance(),
    }

    def table() -> None:
        for name in worlds:
            overhead = report["remote_overhead_per_proposal"].get(name)
            extra = f", overhead {overhead:+.0%}" if overhead is not None else ""
            print(
                f"{name:16s} planning {report['planning_pairs_per_s'][name]:9.0f} pairs/s; "
                f"proposal {propose_s[name]:.2f} s{extra}"
            )

    emit(report, args.out, args.json, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
