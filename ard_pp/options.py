"""Command-line options shared by `ard` and the benchmark scripts, importable without JAX."""

from __future__ import annotations

from argparse import ArgumentParser


def add_executor_arguments(parser: ArgumentParser) -> None:
    """The `--executor`, `--ray-address` and `--workers` options of the command-line tools."""
    group = parser.add_argument_group("where planning runs")
    group.add_argument(
        "--executor",
        default="local",
        choices=["local", "ray", "processes"],
        help="planning executor: threads here, a Ray cluster, or worker processes at a lower CPU priority",
    )
    group.add_argument("--ray-address", default=None, help="Ray cluster to join (default: start a local one)")
    group.add_argument(
        "--workers", type=int, default=None, help="threads (local), Ray tasks in flight or worker processes"
    )
