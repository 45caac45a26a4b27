"""What every benchmark script does with its report: write it to --out, print JSON or a table."""

from __future__ import annotations

import json
from collections.abc import Callable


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
    """`--planner` (a preset name), `--chunk-sizes` (e.g. 1,256,4096 for a GPU) and the executor options."""
    from ard_pp.executors import add_executor_arguments
    from ard_pp.plan import DEFAULT, PRESETS

    parser.add_argument("--planner", default=DEFAULT.name, choices=sorted(PRESETS), help="planner preset")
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


def planner_from_args(args):
    """The planner preset the options name, with their buckets; also sets up the executor they ask for."""
    from ard_pp.executors import configure_from_args
    from ard_pp.plan import PRESETS

    configure_from_args(args)
    return with_chunk_sizes(PRESETS[args.planner], args.chunk_sizes)
