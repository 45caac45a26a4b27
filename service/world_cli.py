"""`ard world serve`: the command line (light: the world and grpc load only once flags are good).

ard world serve --world lavaland --port 50061 [--host 127.0.0.1] [--token T] [--tls-cert C --tls-key K]
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading

from ard_pp.names import installed_world_names


def main(argv: list[str] | None = None) -> int:
    env = os.environ
    parser = argparse.ArgumentParser(
        prog="ard world serve", description="Serve an installed world as an ard.v1 WorldService."
    )
    parser.add_argument("--world", default="lavaland", help="an installed world (`ard worlds`)")
    parser.add_argument(
        "--host", default=env.get("ARD_WORLD_HOST", "127.0.0.1"), help="bind address (default 127.0.0.1)"
    )
    parser.add_argument("--port", type=int, default=int(env.get("ARD_WORLD_PORT", "50061")), help="0 picks a free port")
    parser.add_argument(
        "--token", action="append", default=None, help="accepted bearer token (repeatable; or ARD_WORLD_TOKEN)"
    )
    parser.add_argument("--tls-cert", default=env.get("ARD_WORLD_TLS_CERT"), help="PEM certificate (with --tls-key)")
    parser.add_argument("--tls-key", default=env.get("ARD_WORLD_TLS_KEY"), help="PEM private key")
    parser.add_argument("--workers", type=int, default=4, help="requests served at once")
    args = parser.parse_args(argv)
    if bool(args.tls_cert) != bool(args.tls_key):
        parser.error("--tls-cert and --tls-key go together")
    if args.world not in installed_world_names():
        parser.error(f"unknown world {args.world!r}; installed: {', '.join(installed_world_names())}")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    # Imported only now, so that --help and bad flags answer at once.
    from ard_pp.env import make_world
    from ard_pp_service.world_server import WorldServicer, build_world_server

    world = make_world(args.world)
    tokens = args.token if args.token is not None else [t for t in env.get("ARD_WORLD_TOKEN", "").split(",") if t]
    try:
        server, port = build_world_server(
            WorldServicer(world, tokens), args.host, args.port, args.tls_cert, args.tls_key, args.workers
        )
        server.start()
    except (RuntimeError, OSError) as error:
        sys.stderr.write(f"ard world serve: cannot start on {args.host}:{args.port}: {error}\n")
        return 2
    # One line that tools (and tests) can wait for, like `ard serve`'s.
    sys.stdout.write(f"world {world.name} serving on {args.host}:{port}\n")
    sys.stdout.flush()
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    stop.wait()
    server.stop(grace=2).wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
