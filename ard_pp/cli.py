"""The `ard` command line.

ard demo      an assisted design session (simulated designer), max-info against random
ard initial   plan and render the paper's two initial environments
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def _initial(args: argparse.Namespace) -> int:
    """Plan and render the paper's two initial environments with w* and a cone-blind proxy."""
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
            row = {"task": f"T{t + 1}", "design": name, "true_reward": float(true_rewards[i]), "violations": flagged}
            summary.append(row)

    for t in range(len(tasks)):
        trajectories = {name: result.states[d * len(tasks) + t] for d, name in enumerate(designs)}
        path = os.path.join(args.out, f"initial_task_T{t + 1}.png")
        render_environment_png(tasks[t], trajectories, title=f"initial environment T{t + 1}", path=path)
        print(f"wrote {path}")
    with open(os.path.join(args.out, "summary.json"), "w") as handle:
        json.dump(summary, handle, indent=2)
    return 0


def _preset(args: argparse.Namespace):
    import dataclasses

    from ard_pp.experiment import PRESETS_BY_NAME

    preset = PRESETS_BY_NAME[args.preset]
    overrides = {
        "num_iterations": args.iterations,
        "num_normalisers": args.normalisers,
        "num_particles": args.particles,
        "num_candidates": args.candidates,
        "planner": args.planner,
    }
    return dataclasses.replace(preset, **{k: v for k, v in overrides.items() if v is not None})


def _demo(args: argparse.Namespace) -> int:
    """An assisted design session with the simulated designer: max-info against random."""
    from tqdm import tqdm

    from ard_pp import figures
    from ard_pp.experiment import RunSpec, run_experiment

    _initial(args)
    preset = _preset(args)
    specs = [RunSpec(seed=args.seed, acquisition=a, mode=args.mode) for a in args.acquisitions.split(",")]
    path = os.path.join(args.out, "demo_runs.json")
    print(
        f"\nassisted design ({args.mode} mode, seed {args.seed}, preset {preset.name!r}: K={preset.num_normalisers}, "
        f"N_p={preset.num_particles}, N_cand={preset.num_candidates}, {preset.num_iterations} iterations, "
        f"planner {preset.planner!r}); progress is saved to {path}"
    )
    bar = tqdm(total=len(specs) * preset.num_iterations, desc="design iterations", unit="it", leave=False)
    header = (
        f"{'run':<30} {'it':>2} {'regret post.':>12} {'regret proxy':>12} {'violations post.':>16} "
        f"{'score':>12} {'edge ratio':>10}"
    )

    def log(message: str) -> None:
        if message.startswith("  ") and "iteration" in message:
            bar.update(1)
        else:
            tqdm.write(message)

    try:
        record = run_experiment(specs, preset, path, resume=not args.fresh, log=log)
    except ValueError as error:  # a saved run with other sizes
        bar.close()
        print(f"error: {error} (or pass --fresh to start over)", file=sys.stderr)
        return 2
    bar.close()
    print("\n" + header + "\n" + "-" * len(header))
    for spec in specs:
        run = record.runs[spec.key]
        for row in run["iterations"]:
            violations = sum(row["violations_posterior"].values())
            score = f"{row['proposal_score']:.3f}±{row['proposal_standard_error']:.3f}"
            print(
                f"{spec.key:<30} {row['iteration'] + 1:>2} {row['regret_posterior']:>12.3f} "
                f"{row['regret_proxy']:>12.3f} "
                f"{violations:>16.2f} {score:>12} {row['edge_case_ratio']:>10.2f}"
            )
        final = run["final"]
        print(f"{spec.key:<30} {'end':>2} {final['regret_posterior']:>12.3f} {final['regret_proxy']:>12.3f}")

    figures.plot_regret(record.runs, [args.mode], os.path.join(args.out, "regret.png"), title="assisted design demo")
    figures.plot_edge_case_ratio(record.runs, [args.mode], os.path.join(args.out, "edge_case_ratio.png"))
    for spec in specs:
        picture = os.path.join(args.out, f"proposals_{spec.acquisition}.png")
        figures.plot_proposals(record.runs[spec.key], preset.planner_config(), picture)
    print(f"\nwrote {args.out}/regret.png, edge_case_ratio.png and proposals_*.png")
    return 0


def main(argv: list[str] | None = None) -> int:
    from ard_pp.executors import add_executor_arguments, configure_from_args

    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["serve"]:
        # The service is a separate package (ard_pp itself knows nothing of grpc).
        from service.app import main as serve_main

        return serve_main(argv[1:])
    parser = argparse.ArgumentParser(prog="ard", description="Assisted reward design: inference and proposals.")
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser("demo", help="an assisted design session with the simulated designer")
    demo.add_argument("--out", default="out/demo", help="folder for the pictures, tables and JSON")
    demo.add_argument("--preset", default="demo", choices=["demo", "reduced", "paper", "tiny"], help="sizes")
    demo.add_argument("--mode", default="joint", choices=["joint", "independent"])
    demo.add_argument("--acquisitions", default="max_info,random", help="comma-separated acquisitions")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--iterations", type=int, default=None, help="override the preset's iterations")
    demo.add_argument("--normalisers", type=int, default=None, help="override K (paper: 3000)")
    demo.add_argument("--particles", type=int, default=None, help="override N_p (paper: 500)")
    demo.add_argument("--candidates", type=int, default=None, help="override N_cand (paper: 64)")
    demo.add_argument("--planner", default=None, help="planner preset name")
    demo.add_argument("--fresh", action="store_true", help="ignore a saved run in --out instead of resuming it")
    add_executor_arguments(demo)
    demo.set_defaults(handler=_demo)
    initial = commands.add_parser("initial", help="plan and render the paper's two initial environments")
    initial.add_argument("--out", default="out/initial")
    initial.set_defaults(handler=_initial)
    commands.add_parser("serve", help="serve the ard.v1 gRPC API (ard serve --help)", add_help=False)
    args = parser.parse_args(argv)
    if getattr(args, "executor", "local") != "local" or getattr(args, "workers", None):
        configure_from_args(args)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
