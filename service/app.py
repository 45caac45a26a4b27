"""Server assembly and the `ard serve` command.

    ard serve --port 50051 --db ard.sqlite [--host 127.0.0.1] [--token T] [--tls-cert C --tls-key K]

Every flag has an environment variable (ARD_HOST, ARD_PORT, ARD_DB, ARD_TOKEN (comma-separated),
ARD_TLS_CERT, ARD_TLS_KEY, ARD_MAX_MESSAGE_BYTES, ARD_WORKERS, ARD_WARM_UP (comma-separated),
ARD_EXECUTOR, ARD_EXECUTOR_WORKERS, ARD_EXECUTOR_NICE, ARD_COMPUTE_NICE, ARD_ASYNC_DISPATCH). Binds
127.0.0.1 unless told otherwise.

Where planning runs: interactive plans (PlanTrajectories) always run in this process, on its
interactive threads. The rest (updates' normalisers, proposals, evaluations, renders) plans through
`--executor`: `local` (default: threads of this process), `processes` (`--executor-workers`
spawned worker processes, one per core by default, at `--executor-nice` (default 10) below this
process, so the operating system runs the interactive plans first; they warm up the `--warm-up`
worlds too) or `ray` (`--ray-address`). The compute threads that run those calls (and the threads
they plan on, and what they compile) run `--compute-nice` (default 10, Linux) below the interactive
threads, whichever the executor. JAX runs each computation on the thread that asks for it
(`run_computations_inline`; `--async-dispatch` for JAX's own asynchronous dispatch), so those
priorities hold for the computations themselves.

Warm-up: the worlds named by `--warm-up` (default: the default world, `highway`, which a session
that names no world gets) have their default planner compiled in the background at start; until
that is done, health reports the RewardDesignService NOT_SERVING (the process itself SERVING) and
calls are answered, only slower. `--warm-up none` (or `--no-warmup`) compiles nothing up front:
each world then compiles on its first session, and health is SERVING at once.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import sys
from dataclasses import dataclass, field

from ard_pp.names import DEFAULT_WORLD
from ard_pp_service.memory_lock import add_lock_memory_flag
from ard_pp_service.remote_settings import WorldCallPolicy, parse_endpoint

log = logging.getLogger(__name__)

# The interpreter's GIL switch interval in the server process (see main).
INTERACTIVE_SWITCH_INTERVAL_S = 0.001
# `--executor-nice`'s default: ard_pp.process_executor.DEFAULT_NICE (not imported: it imports JAX).
DEFAULT_EXECUTOR_NICE = 10
# `--compute-nice`'s default: the background threads (updates, proposals, evaluations) at a tenth of
# the CPU weight of the interactive ones (nice 10), so a slider's plan is not queued behind them.
DEFAULT_COMPUTE_NICE = 10
EXECUTORS = ("local", "processes", "ray")
COMPUTE_MODES = ("process", "threads")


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
    compute_nice: int = DEFAULT_COMPUTE_NICE  # how much lower the background threads' CPU priority is (Linux)
    warm_up: tuple[str, ...] = (DEFAULT_WORLD,)  # installed worlds whose default planner is compiled at start
    planner_executor: str = "local"  # where background planning runs: "local", "processes" or "ray"
    ray_address: str | None = None
    executor_workers: int | None = None  # processes / threads / Ray tasks of the executor; None: one per core
    executor_nice: int = DEFAULT_EXECUTOR_NICE  # "processes": how much lower the workers' CPU priority is
    allowed_world_endpoints: list[str] = field(default_factory=list)  # "host:port" of WorldServices
    world_token: str | None = None  # bearer token sent to the world endpoints
    world_tls_ca: str | None = None  # PEM roots for TLS to the world endpoints
    world_calls: WorldCallPolicy = field(default_factory=WorldCallPolicy)  # timeouts, retries of world calls
    compilation_cache: str | None = None  # JAX's persistent cache; None: none
    async_dispatch: bool = False  # JAX's CPU client dispatching asynchronously (see run_computations_inline)
    compute: str = "process"  # where updates and proposals compute: "process" (their own) or "threads"
    hold_compute: bool = True  # the computing process is held stopped while interactive calls run
    lock_memory: bool = False  # keep the server's pages in RAM (ard_pp_service.memory_lock)


def settings_from_args(argv: list[str] | None = None) -> ServerSettings:
    env = os.environ
    parser = argparse.ArgumentParser(prog="ard serve", description="Serve the ard.v1 RewardDesignService gRPC API.")
    parser.add_argument("--host", default=env.get("ARD_HOST", "127.0.0.1"), help="bind address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=int(env.get("ARD_PORT", "50051")), help="0 picks a free port")
    parser.add_argument("--db", default=env.get("ARD_DB", "ard.sqlite"), help="SQLite file of the sessions")
    parser.add_argument(
        "--token",
        action="append",
        default=None,
        help="accepted bearer token (repeatable; visible in ps: prefer --token-file)",
    )
    parser.add_argument(
        "--token-file",
        default=env.get("ARD_TOKEN_FILE"),
        help="file of accepted bearer tokens, one per line (or ARD_TOKEN=a,b)",
    )
    parser.add_argument("--tls-cert", default=env.get("ARD_TLS_CERT"), help="PEM certificate chain (with --tls-key)")
    parser.add_argument("--tls-key", default=env.get("ARD_TLS_KEY"), help="PEM private key (with --tls-cert)")
    parser.add_argument(
        "--max-message-bytes",
        type=int,
        default=int(env.get("ARD_MAX_MESSAGE_BYTES", 16 * 1024 * 1024)),
        help="largest request accepted (default 16 MiB)",
    )
    parser.add_argument(
        "--compilation-cache",
        default=env.get("ARD_COMPILATION_CACHE"),
        help="JAX's persistent compilation cache (default: ard-jax-cache beside --db; 'none' turns it off)",
    )
    parser.add_argument("--workers", type=int, default=int(env.get("ARD_WORKERS", "2")), help="compute threads")
    parser.add_argument(
        "--warm-up",
        action="append",
        default=None,
        metavar="WORLD",
        help=f"an installed world whose default planner is compiled at start, while health says NOT_SERVING "
        f"(repeatable; default {DEFAULT_WORLD}, the world of sessions that name none; 'none': nothing, each "
        "world compiles on its first session; or ARD_WARM_UP, comma-separated)",
    )
    parser.add_argument("--no-warmup", action="store_true", help="the same as --warm-up none")
    parser.add_argument(
        "--executor",
        default=env.get("ARD_EXECUTOR", "local"),
        choices=EXECUTORS,
        help="where proposals', updates' and evaluations' planning runs: 'local' (threads of this process), "
        "'processes' (worker processes at a lower CPU priority, so interactive plans, which stay in this "
        "process, are not queued behind it) or 'ray' (default local; or ARD_EXECUTOR)",
    )
    parser.add_argument(
        "--executor-workers",
        type=int,
        default=int(env["ARD_EXECUTOR_WORKERS"]) if env.get("ARD_EXECUTOR_WORKERS") else None,
        help="the executor's worker processes, threads or Ray tasks in flight (default: one per CPU core)",
    )
    parser.add_argument(
        "--executor-nice",
        type=int,
        default=int(env.get("ARD_EXECUTOR_NICE", DEFAULT_EXECUTOR_NICE)),
        help=f"with --executor processes: how much lower the workers' CPU priority is, 0-19 (default "
        f"{DEFAULT_EXECUTOR_NICE})",
    )
    parser.add_argument(
        "--compute-nice",
        type=int,
        default=int(env.get("ARD_COMPUTE_NICE", DEFAULT_COMPUTE_NICE)),
        help="how much lower the CPU priority of the threads that run updates, proposals and evaluations "
        "(and of the threads they plan on) is than that of the interactive calls' threads, 0-19 (Linux; "
        f"default {DEFAULT_COMPUTE_NICE}; or ARD_COMPUTE_NICE)",
    )
    parser.add_argument(
        "--async-dispatch",
        action="store_true",
        default=env.get("ARD_ASYNC_DISPATCH", "").strip().lower() not in ("", "0", "false", "no", "off"),
        help="let JAX's CPU client run computations asynchronously on its own threads, one after another "
        "(default: each on the thread that asks, so a slider's plan never waits behind an update or a "
        "proposal; or ARD_ASYNC_DISPATCH=1)",
    )
    parser.add_argument(
        "--compute",
        choices=COMPUTE_MODES,
        default=env.get("ARD_COMPUTE", "process"),
        help="where updates and proposals compute: 'process', a process of their own whose every thread "
        "runs --compute-nice below the server's (default; with --executor local), or 'threads', the "
        "server's own compute threads (or ARD_COMPUTE)",
    )
    parser.add_argument(
        "--hold-compute",
        action=argparse.BooleanOptionalAction,
        default=env.get("ARD_HOLD_COMPUTE", "1").strip().lower() not in ("0", "false", "no", "off"),
        help="hold the computing process stopped while a slider's plan or a scene is served, and briefly "
        "after, at most 0.2 s at a stretch (default; --no-hold-compute or ARD_HOLD_COMPUTE=0: never)",
    )
    add_lock_memory_flag(parser, "the server's")
    parser.add_argument("--ray-address", default=env.get("ARD_RAY_ADDRESS"), help="Ray cluster (default: local)")
    parser.add_argument(
        "--allow-world-endpoint",
        action="append",
        default=None,
        metavar="HOST:PORT",
        help="a WorldService that sessions may name as grpc://HOST:PORT; HOST:PORT or grpc://HOST:PORT "
        "(repeatable; default none; "
        "or ARD_ALLOW_WORLD_ENDPOINTS, comma-separated)",
    )
    parser.add_argument(
        "--world-token-file",
        default=env.get("ARD_WORLD_TOKEN_FILE"),
        help="file holding the bearer token sent to world endpoints (or ARD_WORLD_TOKEN)",
    )
    parser.add_argument("--world-tls-ca", default=env.get("ARD_WORLD_TLS_CA"), help="PEM roots: TLS to world endpoints")
    calls = WorldCallPolicy()
    for flag, kind, default, what in (
        ("retries", int, calls.retries, "further attempts of a world call while it is UNAVAILABLE"),
        ("retry-backoff", float, calls.backoff_s, "seconds before the first retry (doubling after)"),
        ("retry-max-backoff", float, calls.max_backoff_s, "longest pause between retries, seconds"),
        ("call-timeout", float, calls.call_timeout_s, "seconds one DescribeWorld or GetEnvironments call may take"),
        ("plan-timeout", float, calls.plan_timeout_s, "seconds one Plan request may take"),
        ("render-timeout", float, calls.render_timeout_s, "seconds one RenderEnvironment call may take"),
    ):
        variable = "ARD_WORLD_" + flag.upper().replace("-", "_")
        parser.add_argument(
            f"--world-{flag}", type=kind, default=kind(env.get(variable, default)), help=f"{what} (default {default})"
        )
    args = parser.parse_args(argv)
    allowed = args.allow_world_endpoint
    if allowed is None:
        allowed = [e for e in env.get("ARD_ALLOW_WORLD_ENDPOINTS", "").split(",") if e]
    try:  # HOST:PORT or grpc://HOST:PORT, kept as HOST:PORT (what a session's grpc:// name is matched with)
        allowed = [parse_endpoint(endpoint) for endpoint in allowed]
    except ValueError as error:
        parser.error(f"--allow-world-endpoint: {error}")
    try:
        world_calls = WorldCallPolicy(
            retries=args.world_retries,
            backoff_s=args.world_retry_backoff,
            max_backoff_s=args.world_retry_max_backoff,
            call_timeout_s=args.world_call_timeout,
            plan_timeout_s=args.world_plan_timeout,
            render_timeout_s=args.world_render_timeout,
        )
    except ValueError as error:
        parser.error(f"--world-*: {error}")
    world_token = env.get("ARD_WORLD_TOKEN")
    if args.world_token_file:
        world_token = read_text(parser, args.world_token_file).strip()
    tokens = args.token if args.token is not None else [t for t in env.get("ARD_TOKEN", "").split(",") if t]
    if args.token_file:
        tokens = tokens + [line.strip() for line in read_text(parser, args.token_file).splitlines() if line.strip()]
    if bool(args.tls_cert) != bool(args.tls_key):
        parser.error("--tls-cert and --tls-key go together")
    for path in (args.tls_cert, args.tls_key, args.world_tls_ca):
        if path:
            read_text(parser, path)
    if args.executor_workers is not None and args.executor_workers < 1:
        parser.error(f"--executor-workers must be >= 1, got {args.executor_workers}")
    if not 0 <= args.executor_nice <= 19:
        parser.error(f"--executor-nice must be in [0, 19], got {args.executor_nice}")
    if not 0 <= args.compute_nice <= 19:
        parser.error(f"--compute-nice must be in [0, 19], got {args.compute_nice}")
    if args.compute not in COMPUTE_MODES:  # ARD_COMPUTE, which argparse does not check
        parser.error(f"--compute must be one of {', '.join(COMPUTE_MODES)}, got {args.compute!r}")
    cache = args.compilation_cache
    if cache is None:
        cache = os.path.join(os.path.dirname(os.path.abspath(args.db)), "ard-jax-cache")
    return ServerSettings(
        host=args.host,
        port=args.port,
        db=args.db,
        tokens=tokens,
        tls_cert=args.tls_cert,
        tls_key=args.tls_key,
        max_message_bytes=args.max_message_bytes,
        workers=args.workers,
        compute_nice=args.compute_nice,
        compute=args.compute,
        hold_compute=args.hold_compute,
        lock_memory=args.lock_memory,
        warm_up=warm_up_worlds(parser, args),
        planner_executor=args.executor,
        ray_address=args.ray_address,
        executor_workers=args.executor_workers,
        executor_nice=args.executor_nice,
        allowed_world_endpoints=allowed,
        world_token=world_token,
        world_tls_ca=args.world_tls_ca,
        world_calls=world_calls,
        compilation_cache=None if cache == "none" else cache,
        async_dispatch=args.async_dispatch,
    )


def warm_up_worlds(parser: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[str, ...]:
    """The installed worlds `--warm-up` / ARD_WARM_UP / `--no-warmup` name (exit 2 on an unknown one)."""
    from ard_pp.names import installed_world_names

    names = args.warm_up
    if names is None:
        names = [n for n in os.environ.get("ARD_WARM_UP", DEFAULT_WORLD).split(",") if n.strip()]
    names = [n.strip() for n in names]
    if args.no_warmup or names == ["none"]:
        return ()
    installed = installed_world_names()
    unknown = [n for n in names if n not in installed]
    if unknown:
        parser.error(f"--warm-up: unknown world(s) {unknown}; installed: {', '.join(installed)} (or 'none')")
    return tuple(dict.fromkeys(names))


def read_text(parser: argparse.ArgumentParser, path: str) -> str:
    """A file's text, or one clear line and exit status 2 when it cannot be read."""
    try:
        with open(path) as handle:
            return handle.read()
    except OSError as error:
        parser.error(f"cannot read {path}: {error.strerror}")


def run_computations_inline(inline: bool = True) -> None:
    """Make JAX's CPU client run each computation on the thread that calls it (`inline`, the
    server's default) or dispatch them asynchronously (JAX's default; `--async-dispatch`). Call
    before JAX's backend starts: the server's imports start it, and the client keeps its mode.

    With async dispatch, the CPU client queues the process's computations and runs them one after
    another: a slider's 2 ms plan waited behind whatever update or proposal step was executing
    (`benchmarks/bench_dispatch.py`, jaxlib 0.12, 2 cores: a small computation beside two threads
    running 0.1 s computations took 97 ms at the median, 0.55 ms inline). Inline, each computation
    runs on its caller's thread, at its caller's priority, and does not queue behind the others; a
    plan alone costs about 1 ms more (Lavaland, 1.4 → 2.4 ms: Python no longer overlaps the next
    dispatch). The process is the server's own (its entry point), so no library user's JAX changes."""
    import jax
    from jax._src import xla_bridge

    if xla_bridge.backends_are_initialized():  # too late: the client keeps the mode it was made with
        log.warning("JAX's backend has started: computations keep its dispatch (asynchronous by default)")
    jax.config.update("jax_cpu_enable_async_dispatch", not inline)  # type: ignore[no-untyped-call]


def main(argv: list[str] | None = None) -> int:
    settings = settings_from_args(argv)  # before anything heavy is imported: --help answers at once
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    run_computations_inline(not settings.async_dispatch)  # before the server's imports start JAX's CPU client
    if settings.lock_memory:
        from ard_pp_service.memory_lock import lock_memory

        lock_memory("ard serve")
    from ard_pp_service.server import serve

    # Interactive calls (a plan per slider release, ~2 ms of work) share this process's GIL with
    # proposals and updates, whose Python code between XLA calls holds it: at the default 5 ms
    # switch interval each hand-over of an interactive call (event loop, its thread, back) could
    # wait 5 ms behind them. 1 ms keeps their latency near their work (bench_studio.py). The
    # process is ours (the server's entry point), so this changes no library user's interpreter.
    sys.setswitchinterval(INTERACTIVE_SWITCH_INTERVAL_S)
    asyncio.run(serve(settings))
    return 0


if __name__ == "__main__":
    sys.exit(main())
