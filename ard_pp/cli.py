"""The `ard` command line: `ard demo` plans and renders the paper's two initial environments."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def _demo(args: argparse.Namespace) -> int:
    import numpy as np

    from ard_pp.env import highway
    from ard_pp.plan import DEFAULT, plan_trajectories
    from ard_pp.render import render_environment_png

    os.makedirs(args.out, exist_ok=True)
    world = highway.HighwayWorld()
    # Two reward designs: the true reward, and a proxy that forgot to care about cones, the kind of
    # mistake assisted reward design is meant to surface.
    designs = {
        "true reward w*": highway.TRUE_WEIGHTS,
        "proxy ignoring cones": highway.TRUE_WEIGHTS * np.array([1, 1, 1, 0.01, 1, 1], dtype=np.float32),
    }
    tasks = highway.INITIAL_TASKS
    weights = np.concatenate([np.tile(w, (len(tasks), 1)) for w in designs.values()])
    all_tasks = np.concatenate([tasks] * len(designs))

    print(f"planning {len(weights)} trajectories ({DEFAULT.name} planner preset; first call compiles)...", flush=True)
    started = time.perf_counter()
    result = plan_trajectories(weights, all_tasks, DEFAULT, world)
    print(f"  done in {time.perf_counter() - started:.1f} s")

    true_rewards = result.rewards(highway.TRUE_WEIGHTS)
    header = f"{'task':<5} {'design':<22} {'true reward':>12}  violations"
    print("\n" + header + "\n" + "-" * len(header))
    summary = []
    for d, name in enumerate(designs):
        for t in range(len(tasks)):
            i = d * len(tasks) + t
            flagged = {k: int(v[i]) for k, v in result.violations.items() if v[i]}
            print(f"T{t + 1:<4} {name:<22} {true_rewards[i]:>12.3f}  {flagged or 'none'}")
            summary.append(
                {"task": f"T{t + 1}", "design": name, "true_reward": float(true_rewards[i]), "violations": flagged}
            )

    for t in range(len(tasks)):
        trajectories = {name: result.states[d * len(tasks) + t] for d, name in enumerate(designs)}
        path = os.path.join(args.out, f"initial_task_T{t + 1}.png")
        render_environment_png(tasks[t], trajectories, title=f"initial environment T{t + 1}", path=path)
        print(f"wrote {path}")
    with open(os.path.join(args.out, "summary.json"), "w") as handle:
        json.dump(summary, handle, indent=2)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ard", description="Assisted reward design: inference and proposals.")
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser("demo", help="plan and render the paper's initial environments")
    demo.add_argument("--out", default="out/demo", help="folder for the pictures and summary.json")
    demo.set_defaults(handler=_demo)
    args = parser.parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
