"""Server assembly and the `ard serve` command.

    ard serve --port 50051 --db ard.sqlite [--host 127.0.0.1] [--token T] [--tls-cert C --tls-key K]

Every flag has an environment variable (ARD_HOST, ARD_PORT, ARD_DB, ARD_TOKEN (comma-separated),
ARD_TLS_CERT, ARD_TLS_KEY, ARD_MAX_MESSAGE_BYTES, ARD_WORKERS). Binds 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import signal
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import grpc
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection

from ard_pp_service.ard.v1 import ard_pb2, ard_pb2_grpc
from ard_pp_service.handlers import Authenticator, RewardDesignServicer
from ard_pp_service.sessions import SessionManager
from ard_pp_service.storage import Storage
from ard_pp_service.worlds import WorldCatalog

SERVICE_NAME = ard_pb2.DESCRIPTOR.services_by_name["RewardDesignService"].full_name
log = logging.getLogger("ard.service")


@dataclass
class ServerSettings:
    host: str = "127.0.0.1"
    port: int = 50051
    db: str = "ard.sqlite"
    tokens: list[str] = field(default_factory=list)
    tls_cert: str | None = None
    tls_key: str | None = None
    max_message_bytes: int = 16 * 1024 * 1024
    workers: int = 2
    warmup: bool = True
    planner_executor: str = "local"  # where planning runs: "local" or "ray" (ard_pp.executors)
    ray_address: str | None = None
    allowed_world_endpoints: list[str] = field(default_factory=list)  # "host:port" of WorldServices
    world_token: str | None = None  # bearer token sent to the world endpoints
    world_tls_ca: str | None = None  # PEM roots for TLS to the world endpoints


async def build_server(settings: ServerSettings) -> tuple[grpc.aio.Server, int, Storage]:
    """The server with the RewardDesign service, health checking and reflection; returns its port."""
    options = [
        ("grpc.max_receive_message_length", settings.max_message_bytes),
        ("grpc.max_send_message_length", max(settings.max_message_bytes, 64 * 1024 * 1024)),
    ]
    if settings.planner_executor != "local":
        from ard_pp.executors import make_executor, set_default_executor

        set_default_executor(make_executor(settings.planner_executor, settings.ray_address))
    server = grpc.aio.server(options=options)
    storage = Storage(settings.db)
    executor = ThreadPoolExecutor(max_workers=settings.workers, thread_name_prefix="ard-compute")
    root_certificates = None
    if settings.world_tls_ca:
        with open(settings.world_tls_ca, "rb") as handle:
            root_certificates = handle.read()
    worlds = WorldCatalog(tuple(settings.allowed_world_endpoints), settings.world_token, root_certificates)
    manager = SessionManager(storage, executor, worlds)
    ard_pb2_grpc.add_RewardDesignServiceServicer_to_server(
        RewardDesignServicer(manager, Authenticator(settings.tokens)), server
    )
    health_servicer = health.aio.HealthServicer()
    health_pb2_grpc.add_HealthServicer_to_server(health_servicer, server)
    reflection.enable_server_reflection((SERVICE_NAME, health.SERVICE_NAME, reflection.SERVICE_NAME), server)
    address = f"{settings.host}:{settings.port}"
    if settings.tls_cert and settings.tls_key:
        with open(settings.tls_key, "rb") as key, open(settings.tls_cert, "rb") as cert:
            credentials = grpc.ssl_server_credentials([(key.read(), cert.read())])
        port = server.add_secure_port(address, credentials)
    else:
        port = server.add_insecure_port(address)
    await health_servicer.set(SERVICE_NAME, health_pb2.HealthCheckResponse.SERVING)
    await health_servicer.set("", health_pb2.HealthCheckResponse.SERVING)
    if settings.warmup:
        # Compile the planner's common buckets while the first client connects.
        asyncio.get_running_loop().run_in_executor(executor, _warm_up)
    return server, port, storage


def _warm_up() -> None:
    import numpy as np

    from ard_pp.env import default_world, true_weight_vector
    from ard_pp.plan import plan_trajectories

    world = default_world()
    tasks = world.initial_tasks()
    plan_trajectories(np.tile(true_weight_vector(world), (len(tasks), 1)), tasks, None, world)


async def serve(settings: ServerSettings) -> None:
    server, port, storage = await build_server(settings)
    await server.start()
    # One line that tools (and tests) can wait for.
    print(
        f"ard serving on {settings.host}:{port} (db {settings.db}, tls {'on' if settings.tls_cert else 'off'}, "
        f"auth {'on' if settings.tokens else 'off'})",
        flush=True,
    )
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    await stop.wait()
    await server.stop(grace=5)
    storage.close()


def settings_from_args(argv: list[str] | None = None) -> ServerSettings:
    env = os.environ
    parser = argparse.ArgumentParser(prog="ard serve", description="Serve the ard.v1 RewardDesign gRPC API.")
    parser.add_argument("--host", default=env.get("ARD_HOST", "127.0.0.1"), help="bind address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=int(env.get("ARD_PORT", "50051")), help="0 picks a free port")
    parser.add_argument("--db", default=env.get("ARD_DB", "ard.sqlite"), help="SQLite file of the sessions")
    parser.add_argument("--token", action="append", default=None, help="accepted bearer token (repeatable)")
    parser.add_argument("--tls-cert", default=env.get("ARD_TLS_CERT"))
    parser.add_argument("--tls-key", default=env.get("ARD_TLS_KEY"))
    parser.add_argument(
        "--max-message-bytes", type=int, default=int(env.get("ARD_MAX_MESSAGE_BYTES", 16 * 1024 * 1024))
    )
    parser.add_argument("--workers", type=int, default=int(env.get("ARD_WORKERS", "2")), help="compute threads")
    parser.add_argument("--no-warmup", action="store_true", help="do not pre-compile the planner at start")
    parser.add_argument(
        "--executor", default=env.get("ARD_EXECUTOR", "local"), choices=["local", "ray"], help="where planning runs"
    )
    parser.add_argument("--ray-address", default=env.get("ARD_RAY_ADDRESS"), help="Ray cluster (default: local)")
    parser.add_argument(
        "--allow-world-endpoint",
        action="append",
        default=None,
        metavar="HOST:PORT",
        help="a WorldService that sessions may name as grpc://HOST:PORT (repeatable; default none; "
        "or ARD_ALLOW_WORLD_ENDPOINTS, comma-separated)",
    )
    parser.add_argument(
        "--world-token-file",
        default=env.get("ARD_WORLD_TOKEN_FILE"),
        help="file holding the bearer token sent to world endpoints (or ARD_WORLD_TOKEN)",
    )
    parser.add_argument("--world-tls-ca", default=env.get("ARD_WORLD_TLS_CA"), help="PEM roots: TLS to world endpoints")
    args = parser.parse_args(argv)
    allowed = args.allow_world_endpoint
    if allowed is None:
        allowed = [e for e in env.get("ARD_ALLOW_WORLD_ENDPOINTS", "").split(",") if e]
    for endpoint in allowed:
        host, _, port = endpoint.rpartition(":")
        if not host or not port.isdigit():
            parser.error(f"--allow-world-endpoint takes HOST:PORT, got {endpoint!r}")
    world_token = env.get("ARD_WORLD_TOKEN")
    if args.world_token_file:
        with open(args.world_token_file) as handle:
            world_token = handle.read().strip()
    tokens = args.token if args.token is not None else [t for t in env.get("ARD_TOKEN", "").split(",") if t]
    if bool(args.tls_cert) != bool(args.tls_key):
        parser.error("--tls-cert and --tls-key go together")
    return ServerSettings(
        host=args.host,
        port=args.port,
        db=args.db,
        tokens=tokens,
        tls_cert=args.tls_cert,
        tls_key=args.tls_key,
        max_message_bytes=args.max_message_bytes,
        workers=args.workers,
        warmup=not args.no_warmup,
        planner_executor=args.executor,
        ray_address=args.ray_address,
        allowed_world_endpoints=allowed,
        world_token=world_token,
        world_tls_ca=args.world_tls_ca,
    )


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    asyncio.run(serve(settings_from_args(argv)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
