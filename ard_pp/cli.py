"""The `ard` command line.

ard demo      an assisted design session (simulated designer), max-info against random
ard initial   plan and render a world's initial environments
ard worlds    the installed worlds, with their features and environment size
ard serve     the gRPC service
ard world serve   an installed world as a WorldService (for `grpc://` worlds)
ard studio    the designer's studio in the browser (`ard studio export|report STUDY` for studies)
ard export    a session's reward card from a running service (`ard export SESSION --target HOST:PORT --out DIR`)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported where used at run time: `ard --help` answers without JAX
    from ard_pp.env.base import World
    from ard_pp.executors import Executor
    from ard_pp.experiment import ExperimentPreset


def _executor(args: argparse.Namespace) -> Executor:
    """The executor the `--executor`, `--ray-address` and `--workers` options ask for (a
    LocalExecutor where the command has none)."""
    from ard_pp.executors import LocalExecutor, executor_from_args

    return executor_from_args(args) if hasattr(args, "executor") else LocalExecutor()


def planner_name(world: World, planner: object) -> str:
    """The name `ard worlds` lists for `planner` on `world`: its key in `world.planner_presets`
    (by its own `name`, else by equality), else its `name`, else "default"."""
    presets = world.planner_presets
    own = getattr(planner, "name", None)
    if isinstance(own, str) and own in presets:
        return own
    for name, preset in presets.items():
        if preset == planner:
            return name
    return own if isinstance(own, str) else "default"


def _initial(args: argparse.Namespace, executor: Executor | None = None) -> int:
    """Plan and render the world's initial environments with w* and a proxy blind to one feature."""
    import numpy as np

    from ard_pp.env import blind_spot_of, can_draw, make_world, true_weight_vector
    from ard_pp.plan import plan_trajectories
    from ard_pp.render import render_environment_png

    os.makedirs(args.out, exist_ok=True)
    world = make_world(args.world)
    true_weights = true_weight_vector(world)
    # Two reward designs: the true reward, and a proxy that forgot one feature (the world's
    # `blind_spot` where it names one - the highway's cones, Lavaland's lava - else the one w* weighs
    # most): the kind of mistake assisted reward design should surface.
    blind_spot = blind_spot_of(world)
    forgotten = world.features.index(blind_spot[0]) if blind_spot else int(np.argmax(true_weights))
    blind = true_weights.copy()
    blind[forgotten] *= 0.01
    label = blind_spot[1] if blind_spot else world.features[forgotten]
    designs = {"true reward w*": true_weights, f"proxy ignoring {label}": blind}
    tasks = world.initial_tasks()
    weights = np.concatenate([np.tile(w, (len(tasks), 1)) for w in designs.values()])
    all_tasks = np.concatenate([tasks] * len(designs))

    planner = world.default_planner
    print(
        f"planning {len(weights)} trajectories on {world.name!r} ({planner_name(world, planner)} planner; "
        "the first call compiles)...",
        flush=True,
    )
    started = time.perf_counter()
    result = plan_trajectories(weights, all_tasks, planner, world, executor=executor or _executor(args))
    print(f"  done in {time.perf_counter() - started:.1f} s")

    true_rewards = result.rewards(true_weights)
    header = f"{'task':<5} {'design':<26} {'true reward':>12}  violations"
    print("\n" + header + "\n" + "-" * len(header))
    summary = []
    for d, name in enumerate(designs):
        for t in range(len(tasks)):
            i = d * len(tasks) + t
            flagged = {k: int(v[i]) for k, v in result.violations.items() if v[i]}
            print(f"T{t + 1:<4} {name:<26} {true_rewards[i]:>12.3f}  {flagged or 'none'}")
            row = {"task": f"T{t + 1}", "design": name, "true_reward": float(true_rewards[i]), "violations": flagged}
            summary.append(row)

    for t in range(len(tasks) if can_draw(world) else 0):
        trajectories = {name: result.states[d * len(tasks) + t] for d, name in enumerate(designs)}
        path = os.path.join(args.out, f"initial_task_T{t + 1}.png")
        render_environment_png(tasks[t], trajectories, title=f"initial environment T{t + 1}", path=path, world=world)
        print(f"wrote {path}")
    with open(os.path.join(args.out, "summary.json"), "w") as handle:
        json.dump(summary, handle, indent=2)
    return 0


def _preset(args: argparse.Namespace) -> ExperimentPreset:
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
    from ard_pp.env import can_draw, make_world
    from ard_pp.experiment import RunSpec, run_experiment
    from ard_pp.model import BetaPrior, ModelConfig

    world = make_world(args.world)
    preset = _preset(args)
    planner = preset.planner_config(world)  # an unknown planner fails here, before any planning
    executor = _executor(args)  # passed to everything that plans
    _initial(args, executor)
    specs = [RunSpec(seed=args.seed, acquisition=a, mode=args.mode) for a in args.acquisitions.split(",")]
    # The file does not record the designer's or the model's β: runs with other ones get their own.
    designer_beta = args.designer_beta if args.designer_beta is not None else ModelConfig().beta
    beta_prior = BetaPrior() if args.beta_prior else None
    suffix = ("" if args.designer_beta is None else f"_designer-beta-{designer_beta:g}") + (
        "_beta-ceiling" if args.beta_prior else ""  # the prior's grid stops at the model's β (since 2026-12-23)
    )
    path = os.path.join(args.out, f"demo_runs{suffix}.json")
    rationality = (
        f", designer β {designer_beta:g}, model β {'integrated out' if beta_prior else 'fixed'}" if suffix else ""
    )
    print(
        f"\nassisted design on {world.name!r} ({args.mode} mode, seed {args.seed}, preset {preset.name!r}: "
        f"K={preset.num_normalisers}, N_p={preset.num_particles}, N_cand={preset.num_candidates}, "
        f"{preset.num_iterations} iterations{rationality}, planner {planner_name(world, planner)!r}); "
        f"progress is saved to {path}"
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
        record = run_experiment(
            specs,
            preset,
            path,
            resume=not args.fresh,
            log=log,
            world=world,
            executor=executor,
            designer_beta=designer_beta,
            beta_prior=beta_prior,
        )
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

    title = f"assisted design demo on {world.name}"
    figures.plot_regret(record.runs, [args.mode], os.path.join(args.out, "regret.png"), title=title)
    figures.plot_edge_case_ratio(record.runs, [args.mode], os.path.join(args.out, "edge_case_ratio.png"))
    if can_draw(world):
        for spec in specs:
            picture = os.path.join(args.out, f"proposals_{spec.acquisition}.png")
            figures.plot_proposals(record.runs[spec.key], planner, picture, world=world, executor=executor)
    print(f"\nwrote {args.out}/regret.png, edge_case_ratio.png and proposals_*.png")
    return 0


def _worlds(args: argparse.Namespace) -> int:
    """List the installed worlds (entry points `ard_pp.worlds`) with what the stack knows of them.

    A world is listed by its entry point's name, the name `make_world`, `ard demo --world` and
    CreateSession take; a plug-in whose world names itself otherwise is listed as one that cannot
    load (make_world refuses it), so every name shown can be used.
    """
    from ard_pp.env import describe, installed_worlds, make_world

    rows = []
    for name, point in installed_worlds().items():
        try:
            world = make_world(name)
        except ValueError as error:
            rows.append({"name": name, "entry_point": point.value, "error": str(error)})
            continue
        row = {**describe(world), "name": name, "entry_point": point.value}  # make_world checked name == world.name
        row["num_devel"], row["num_deploy"] = len(world.devel_tasks()), len(world.deploy_tasks())
        rows.append(row)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for row in rows:
        if "error" in row:
            print(f"{row['name']}  ({row['entry_point']})\n  cannot load: {row['error']}\n")
            continue
        parts = {"difficulty": "difficulty", "can_draw": "draw", "has_scene": "scene", "can_rescore": "rescore"}
        optional = [shown for key, shown in parts.items() if row[key]]
        optional += ["true weights"] if row["true_weights"] else []
        print(
            f"{row['name']}  ({row['entry_point']})\n"
            f"  features        {', '.join(row['features'])}\n"
            f"  extra features  {', '.join(row['extra_features']) or '-'}\n"
            f"  environment     {row['task_dim']} numbers; {row['num_devel']} candidate, {row['num_deploy']} deploy, "
            f"{row['num_initial']} initial\n"
            f"  violations      {', '.join(row['violations'])}\n"
            f"  planners        {', '.join(row['planners'])}\n"
            f"  regret floor    {row['reward_min']:g}; has {', '.join(optional) or 'nothing optional'}\n"
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The `ard` parser (built without importing JAX, so `--help` answers at once)."""
    from ard_pp import __version__
    from ard_pp.names import DEFAULT_WORLD
    from ard_pp.options import add_executor_arguments

    parser = argparse.ArgumentParser(prog="ard", description="Assisted reward design: inference and proposals.")
    parser.add_argument("--version", action="version", version=f"ard {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    demo = commands.add_parser("demo", help="an assisted design session with the simulated designer")
    demo.add_argument("--out", default="out/demo", help="folder for the pictures, tables and JSON")
    demo.add_argument("--world", default=DEFAULT_WORLD, help="an installed world (see `ard worlds`)")
    demo.add_argument("--preset", default="demo", choices=["demo", "reduced", "paper", "tiny", "ird"], help="sizes")
    demo.add_argument("--mode", default="joint", choices=["joint", "independent"], help="how proxies are evidence")
    demo.add_argument("--acquisitions", default="max_info,random", help="comma-separated acquisitions")
    demo.add_argument("--seed", type=int, default=0, help="the run's seed")
    demo.add_argument("--iterations", type=int, default=None, help="override the preset's iterations")
    demo.add_argument("--normalisers", type=int, default=None, help="override K (paper: 3000)")
    demo.add_argument("--particles", type=int, default=None, help="override N_p (paper: 500)")
    demo.add_argument("--candidates", type=int, default=None, help="override N_cand (paper: 64)")
    demo.add_argument("--planner", default=None, help="one of the world's planner presets (default: its default)")
    demo.add_argument("--fresh", action="store_true", help="ignore a saved run in --out instead of resuming it")
    demo.add_argument(
        "--designer-beta",
        type=float,
        default=None,
        help="the simulated designer's rationality (default: the model's 0.1)",
    )
    demo.add_argument(
        "--beta-prior",
        action="store_true",
        help="integrate the designer's rationality out (log-uniform, 0.01x-1x the model's beta) instead of fixing it",
    )
    add_executor_arguments(demo)
    demo.set_defaults(handler=_demo)
    initial = commands.add_parser("initial", help="plan and render a world's initial environments")
    initial.add_argument("--out", default="out/initial", help="folder for the pictures and summary.json")
    initial.add_argument("--world", default=DEFAULT_WORLD, help="an installed world (see `ard worlds`)")
    initial.set_defaults(handler=_initial)
    worlds = commands.add_parser("worlds", help="list the installed worlds with their features and environment size")
    worlds.add_argument("--json", action="store_true", help="print JSON instead of a table")
    worlds.set_defaults(handler=_worlds)
    commands.add_parser("serve", help="serve the ard.v1 gRPC API (ard serve --help)", add_help=False)
    world = commands.add_parser("world", help="serve an installed world as an ard.v1 WorldService")
    world_commands = world.add_subparsers(dest="world_command", required=True)
    world_commands.add_parser("serve", help="ard world serve --world NAME --port P (see its --help)", add_help=False)
    commands.add_parser("studio", help="the designer's studio in the browser (ard studio --help)", add_help=False)
    commands.add_parser(
        "export", help="a session's reward card from a running service (ard export --help)", add_help=False
    )
    return parser


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse bad flags before any work (parser.error exits with status 2 and one line)."""
    from ard_pp.names import ACQUISITIONS, installed_world_names

    world = getattr(args, "world", None)
    if world is not None and world not in installed_world_names():
        parser.error(f"unknown world {world!r}; installed: {', '.join(installed_world_names())}")
    if getattr(args, "acquisitions", None) is not None:
        unknown = [a for a in args.acquisitions.split(",") if a not in ACQUISITIONS]
        if unknown or not args.acquisitions:
            parser.error(f"unknown acquisition(s) {unknown}; known: {', '.join(ACQUISITIONS)}")
    beta = getattr(args, "designer_beta", None)
    if beta is not None and not (math.isfinite(beta) and beta > 0):
        parser.error(f"--designer-beta must be a positive finite number, got {beta}")
    for name in ("iterations", "normalisers", "particles", "candidates", "workers"):
        value = getattr(args, name, None)
        if value is not None and value < 1:
            parser.error(f"--{name} must be a positive integer, got {value}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["serve"]:
        return _service_main("ard_pp_service.app")(argv[1:])
    if argv[:2] == ["world", "serve"]:
        return _service_main("ard_pp_service.world_cli")(argv[2:])
    if argv[:1] == ["studio"]:
        return _service_main("ard_pp_studio.cli")(argv[1:])
    if argv[:1] == ["export"]:
        return _service_main("ard_pp_service.export_cli")(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    check_args(parser, args)
    handler: Callable[[argparse.Namespace], int] = args.handler  # set_defaults(handler=...) in build_parser
    return handler(args)


def _service_main(module: str) -> Callable[[list[str]], int]:
    """`main(argv) -> exit status` of a module of the service, a separate package (ard_pp itself knows
    nothing of grpc): imported by name, so ard_pp imports and type-checks without it."""
    import importlib

    service_main: Callable[[list[str]], int] = importlib.import_module(module).main
    return service_main


if __name__ == "__main__":
    sys.exit(main())
