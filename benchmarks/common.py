"""What every benchmark script does with its report: say where it ran, write it to --out, print
JSON or a table."""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable
from typing import Any


def provenance() -> dict[str, Any]:
    """Where and when a benchmark ran: {"machine": {...}, "versions": {...}, "date": "YYYY-MM-DD"}."""
    import jax
    import numpy as np

    from ard_pp.experiment import recording_machine

    return {
        "machine": {**recording_machine(), "platform": platform.platform()},
        "versions": {"python": platform.python_version(), "jax": jax.__version__, "numpy": np.__version__},
        "date": time.strftime("%Y-%m-%d"),
    }


def emit(report: dict, out: str | None, as_json: bool, table: Callable[[], None]) -> None:
    """Write `report` as JSON to `out` (when given), then print it as JSON or call `table`."""
    text = json.dumps(report, indent=2, default=float)
    if out:
        with open(out, "w") as handle:
            handle.write(text + "\n")
    if as_json:
        print(text)
    else:
        table()


def add_planner_arguments(parser) -> None:
    """`--world`, `--planner` (one of the world's presets), `--chunk-sizes` (e.g. 1,256,4096 for a
    GPU) and the executor options (`executor_from_args` builds the executor they ask for)."""
    from ard_pp.env import DEFAULT_WORLD
    from ard_pp.options import add_executor_arguments

    parser.add_argument("--world", default=DEFAULT_WORLD, help="an installed world (`ard worlds`)")
    parser.add_argument("--planner", default=None, help="one of the world's planner presets (default: its default)")
    parser.add_argument(
        "--chunk-sizes", default=None, help="comma-separated planner buckets (default: the preset's; GPUs want large)"
    )
    add_executor_arguments(parser)


def with_chunk_sizes(config, chunk_sizes: str | None):
    """`config` with the buckets of `--chunk-sizes` (unchanged when None)."""
    import dataclasses

    if not chunk_sizes:
        return config
    return dataclasses.replace(config, chunk_sizes=tuple(int(size) for size in chunk_sizes.split(",")))


def world_from_args(args):
    """The world `--world` names."""
    from ard_pp.env import make_world

    return make_world(args.world)


def executor_from_args(args):
    """The executor `--executor`, `--ray-address` and `--workers` ask for: pass it to every planning call."""
    from ard_pp.executors import executor_from_args as build

    return build(args)


def planner_from_args(args, world=None):
    """The planner preset the options name on the world (`--world` unless given), with their
    buckets (the executor is `executor_from_args`, passed explicitly)."""
    world = world if world is not None else world_from_args(args)
    presets = world.planner_presets
    if args.planner is not None and args.planner not in presets:
        raise SystemExit(f"unknown planner {args.planner!r} on world {world.name!r}; known: {sorted(presets)}")
    planner = presets[args.planner] if args.planner is not None else world.default_planner
    return with_chunk_sizes(planner, args.chunk_sizes)
