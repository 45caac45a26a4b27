"""`ard studio`: the designer's studio in the browser.

    ard studio [--host 127.0.0.1] [--port 8765] [--service HOST:PORT] [--home DIR]
               [--admin-token T] [--service-token T] [--warm-up WORLD]
    ard studio export STUDY [--out DIR]
    ard studio report STUDY [--out DIR]

Every flag has an environment variable: ARD_STUDIO_HOST, ARD_STUDIO_PORT, ARD_STUDIO_SERVICE,
ARD_STUDIO_HOME, ARD_STUDIO_ADMIN_TOKEN, ARD_STUDIO_SERVICE_TOKEN.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from collections.abc import Callable
from pathlib import Path

from ard_pp_service.memory_lock import add_lock_memory_flag
from ard_pp_studio.launcher import StudioOptions, is_loopback

DEFAULT_HOME = "~/.local/share/ard-pp/studio"
# Subcommands of their own modules (study exports and reports), dispatched before argparse.
SUBCOMMANDS = {"export": "ard_pp_studio.export", "report": "ard_pp_studio.report"}


def parse_options(argv: list[str]) -> StudioOptions:
    """The options of `ard studio` (exit 2 with one line on a bad one)."""
    env = os.environ
    parser = argparse.ArgumentParser(
        prog="ard studio",
        description="The designer's studio in the browser, a client of the RewardDesignService "
        "(`ard studio export|report STUDY` for a study's data and figure).",
    )
    parser.add_argument("--host", default=env.get("ARD_STUDIO_HOST", "127.0.0.1"), help="bind address")
    parser.add_argument(
        "--port", type=int, default=int(env.get("ARD_STUDIO_PORT", "8765")), help="port (0 picks a free one)"
    )
    parser.add_argument(
        "--service",
        default=env.get("ARD_STUDIO_SERVICE"),
        metavar="HOST:PORT",
        help="a running `ard serve`; default: start one of the studio's own over HOME/ard.sqlite",
    )
    parser.add_argument(
        "--home",
        default=env.get("ARD_STUDIO_HOME", DEFAULT_HOME),
        help="the studio's folder: its store and its own service's sessions "
        f"(default $ARD_STUDIO_HOME or {DEFAULT_HOME})",
    )
    parser.add_argument(
        "--admin-token",
        default=env.get("ARD_STUDIO_ADMIN_TOKEN"),
        help="the admin's bearer token (default: a fresh one, printed in the address to open)",
    )
    parser.add_argument(
        "--service-token", default=env.get("ARD_STUDIO_SERVICE_TOKEN"), help="bearer token for --service"
    )
    parser.add_argument(
        "--warm-up",
        action="append",
        default=None,
        metavar="WORLD",
        help="a world the studio's own service compiles before the studio opens (repeatable; default none)",
    )
    add_lock_memory_flag(parser, "the studio's (and its own service's)")
    args = parser.parse_args(argv)
    if not 0 <= args.port <= 65535:
        parser.error(f"--port must be in 0..65535, got {args.port}")
    if not is_loopback(args.host) and not args.admin_token:
        parser.error(
            f"--host {args.host} is reachable from other machines: set --admin-token (or ARD_STUDIO_ADMIN_TOKEN) "
            "explicitly; the studio speaks plain HTTP, so put it behind a TLS proxy"
        )
    if args.service is not None and args.warm_up:
        parser.error("--warm-up applies to the studio's own service only (not with --service)")
    return StudioOptions(
        host=args.host,
        port=args.port,
        service=args.service,
        home=Path(args.home).expanduser(),
        admin_token=args.admin_token or None,
        service_token=args.service_token or None,
        warm_up=tuple(args.warm_up or ()),
        lock_memory=args.lock_memory,
    )


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] and argv[0] in SUBCOMMANDS:
        sub_main: Callable[[list[str]], int] = importlib.import_module(SUBCOMMANDS[argv[0]]).main
        return sub_main(argv[1:])
    options = parse_options(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from ard_pp_studio.launcher import run

    return run(options)


if __name__ == "__main__":
    sys.exit(main())
