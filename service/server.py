"""Assembling the server (imported only when it starts, so `ard serve --help` answers at once)."""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING

import grpc
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection

from ard_pp_service.app import ServerSettings
from ard_pp_service.ard.v1 import ard_pb2, ard_pb2_grpc
from ard_pp_service.auth import Authenticator
from ard_pp_service.handlers import RewardDesignServicer
from ard_pp_service.heap import freeze_startup_heap
from ard_pp_service.sessions import SessionManager
from ard_pp_service.storage import Storage
from ard_pp_service.worlds import WorldCatalog

if TYPE_CHECKING:
    from ard_pp.executors import Executor as PlanningExecutor
    from ard_pp_service.compute_process import ComputeProcess

# The largest interactive plan warmed up at start: a slider's plan (1 pair), a proposal's posterior
# draws (the studio plans 6 with the weights), a joint design's environments.
INTERACTIVE_WARM_PAIRS = 16
SERVICE_NAME = ard_pb2.DESCRIPTOR.services_by_name["RewardDesignService"].full_name
log = logging.getLogger(__name__)


def use_compilation_cache(directory: str | None) -> None:
    """Keep JAX's compiled functions in `directory` across restarts (None: no persistent cache).

    A server process owns its JAX settings, so it may set them (the library never does on its own:
    `ard_pp.enable_compilation_cache` is called explicitly, here).
    """
    if not directory:
        return
    from ard_pp.compilation_cache import enable_compilation_cache

    enable_compilation_cache(directory)


def lower_thread_priority(nice: int) -> None:
    """Lower the calling thread's CPU priority by `nice` (0-19; capped at 19), and with it that of
    every thread it starts from now on (the local executor's planning threads). Linux gives each
    thread a niceness of its own; elsewhere a process has one, shared with the interactive threads,
    so nothing is changed there."""
    if nice <= 0:
        return
    if not sys.platform.startswith("linux"):
        log.debug("compute threads keep the process's priority: per-thread niceness is Linux's")
        return
    _lower_priority(threading.get_native_id(), nice)


def _lower_priority(thread: int, nice: int) -> None:
    """Raise thread `thread`'s niceness by `nice`, capped at 19 (Linux: per thread)."""
    os.setpriority(os.PRIO_PROCESS, thread, min(19, os.getpriority(os.PRIO_PROCESS, thread) + nice))


# XLA's thread pools that run compiled programs: interactive plans execute on them (their
# intra-op work), so they keep the server's priority.
EXECUTION_THREAD_NAMES = ("tf_XLAEigen", "tf_XLAExecute")


def _native_threads() -> dict[int, str]:
    """This process's thread ids -> their kernel names (Linux's /proc; {} elsewhere)."""
    names: dict[int, str] = {}
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return names
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/comm") as handle:
                names[int(tid)] = handle.read().strip()
        except OSError:  # the thread ended meanwhile
            continue
    return names


def start_jax(compute_nice: int) -> tuple[int, ...]:
    """Make sure JAX's CPU client and its compiler pool exist, then lower the compiler's threads by
    `compute_nice`.

    Threads inherit the priority of the thread that starts them. JAX's client starts on the main
    thread, at the server's priority (importing BlackJAX already starts it), not on a lowered
    compute thread, which would lower the interactive plans' execution pools too. XLA compiles on a
    pool of its own, started by the first compilation and used by every later one whoever asks
    (measured, jaxlib 0.12): left at the server's priority, a proposal's first update in a new
    observation bucket kept two of its threads busy for seconds beside the participants'
    re-planning (0.9 of a core while proposals ran, with the process executor). So a first
    compilation is made here if none was, and then every thread that is neither Python's nor an
    execution pool's (`EXECUTION_THREAD_NAMES`) – the compiler's pools, and BLAS's, which
    interactive plans do not use – runs at the compute threads' priority. Two consequences: a
    world's first interactive plan compiles at that priority too (slower while proposals run;
    `--warm-up` compiles before anyone plans), and helper threads LLVM starts later, for a large
    compilation, take the priority of the thread that asked (little work, measured).

    Returns:
      The ids of the threads lowered (none off Linux or with `compute_nice` 0).
    """
    import jax
    import numpy as np

    jax.jit(lambda x: x + 1)(np.float32(0)).block_until_ready()  # the compiler's pool exists from here on
    if compute_nice <= 0 or not sys.platform.startswith("linux"):
        return ()
    native = _native_threads()  # before Python's list: a Python thread started between is never lowered
    python_threads = {thread.native_id for thread in threading.enumerate()}
    lowered = []
    for tid, name in native.items():
        if tid in python_threads or name.startswith(EXECUTION_THREAD_NAMES):
            continue
        try:
            _lower_priority(tid, compute_nice)
        except OSError:  # the thread ended meanwhile
            continue
        lowered.append(tid)
    log.debug("XLA's compiling threads (and BLAS's) %s lowered by %d", lowered, compute_nice)
    return tuple(lowered)


async def build_server(
    settings: ServerSettings,
) -> tuple[grpc.aio.Server, int, Storage, asyncio.Future[None] | None, PlanningExecutor, ComputeProcess | None]:
    """The server with the RewardDesign service, health checking and reflection; returns it, its
    port, its storage, the warm-up's readiness task (None without warm-up), the planning executor
    and the computing process (None: updates and proposals on the compute threads), both shut down
    with the server."""
    options = [
        ("grpc.max_receive_message_length", settings.max_message_bytes),
        ("grpc.max_send_message_length", max(settings.max_message_bytes, 64 * 1024 * 1024)),
        ("grpc.so_reuseport", 0),  # a port in use is an error, not a second server sharing it
    ]
    from ard_pp.executors import make_executor

    # Where planning runs, handed to the session manager and from it to every planning call made on
    # the compute threads (explicitly: nothing process-wide is set). Interactive plans never use it:
    # they run inline on the interactive threads (ard_pp_service.interactive).
    start_jax(settings.compute_nice)  # before the compute threads and any worker exist
    planning_executor = make_executor(
        settings.planner_executor,
        settings.ray_address,
        settings.executor_workers,
        nice=settings.executor_nice,
        compilation_cache=settings.compilation_cache,
        warm_up=settings.warm_up,
    )
    server = grpc.aio.server(options=options)
    storage = Storage(settings.db)
    executor = ThreadPoolExecutor(
        max_workers=settings.workers,
        thread_name_prefix="ard-compute",
        initializer=lower_thread_priority,
        initargs=(settings.compute_nice,),
    )
    root_certificates = None
    if settings.world_tls_ca:
        with open(settings.world_tls_ca, "rb") as handle:
            root_certificates = handle.read()
    worlds = WorldCatalog(
        tuple(settings.allowed_world_endpoints), settings.world_token, root_certificates, settings.world_calls
    )
    compute_process = None
    if settings.compute == "process" and planning_executor.name == "local":
        # Updates and proposals in a process of their own, every thread of it below this one's;
        # with worker processes or Ray the planning leaves this process already (threads wait for it).
        from ard_pp_service.compute_process import ComputeProcess

        compute_process = ComputeProcess(
            settings.compute_nice,
            settings.workers,
            settings.executor_workers,
            inline=not settings.async_dispatch,
            compilation_cache=settings.compilation_cache,
            hold_for_interactive=settings.hold_compute,
        )
    manager = SessionManager(
        storage, executor, worlds, planning_executor=planning_executor, compute_process=compute_process
    )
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
    # The process is alive at once; the service reports ready once the planners of the worlds it
    # warms up (`--warm-up`) are compiled (from the persistent cache after the first start). Calls
    # are answered meanwhile, only slower.
    await health_servicer.set("", health_pb2.HealthCheckResponse.SERVING)
    if settings.warm_up:
        await health_servicer.set(SERVICE_NAME, health_pb2.HealthCheckResponse.NOT_SERVING)
        warming = asyncio.get_running_loop().run_in_executor(
            executor, _warm_up, settings.warm_up, planning_executor, worlds
        )

        async def ready() -> None:
            try:
                await warming
            except Exception:  # a failed warm-up costs speed, never service
                log.exception("warm-up failed")
            await health_servicer.set(SERVICE_NAME, health_pb2.HealthCheckResponse.SERVING)
            freeze_startup_heap("after the warm-up")  # its compiled planners live as long as the server

        return server, port, storage, asyncio.ensure_future(ready()), planning_executor, compute_process
    await health_servicer.set(SERVICE_NAME, health_pb2.HealthCheckResponse.SERVING)
    return server, port, storage, None, planning_executor, compute_process


def _warm_up(world_names: tuple[str, ...], planning_executor: PlanningExecutor, worlds: WorldCatalog) -> None:
    """Compile the default planner of each named installed world: plan its initial environments
    under w* (or unit weights where it has no true reward), in this process (where interactive
    plans run) and, where planning runs elsewhere, there too (worker processes warm themselves up:
    this waits for them); then, as interactive calls plan (inline), every bucket of up to
    `INTERACTIVE_WARM_PAIRS` pairs: a first plan of a bucket traces the planner while holding the
    GIL (a tenth of a second and more), which would stall every call of this process the first
    time a page asks for a proposal's posterior draws. The worlds are the catalog's, shared by the
    sessions on them, with their candidate and deploy sets made here rather than by the first
    proposal."""
    import time

    import numpy as np

    from ard_pp.env import has_true_weights, true_weight_vector
    from ard_pp.executors import LocalExecutor
    from ard_pp.plan import plan_trajectories
    from ard_pp.process_executor import ProcessExecutor
    from ard_pp_service.interactive import InlineExecutor

    here = LocalExecutor()
    inline = InlineExecutor()
    elsewhere = not isinstance(planning_executor, (LocalExecutor, ProcessExecutor))
    for name in world_names:
        started = time.perf_counter()
        world = worlds.resolve(name)
        world.devel_tasks()  # made here, once, not by the first proposal (which counts them)
        world.deploy_tasks()
        tasks = world.initial_tasks()
        weights = true_weight_vector(world) if has_true_weights(world) else np.ones(len(world.features), np.float32)
        for executor in (here, planning_executor) if elsewhere else (here,):
            plan_trajectories(np.tile(weights, (len(tasks), 1)), tasks, None, world, executor=executor)
        for bucket in world.default_planner.chunk_sizes:
            if bucket <= INTERACTIVE_WARM_PAIRS:
                pairs = np.tile(weights, (bucket, 1)), np.tile(tasks[:1], (bucket, 1))
                plan_trajectories(*pairs, None, world, executor=inline)
        seconds = time.perf_counter() - started
        log.info("warm-up: %s planner of world %s ready in %.1f s", world.default_planner.name, name, seconds)
    if isinstance(planning_executor, ProcessExecutor):
        started = time.perf_counter()
        if not planning_executor.wait_ready():
            log.warning("warm-up: the planning workers were not ready in time")
        log.info("warm-up: planning workers ready %.1f s later", time.perf_counter() - started)


async def serve(settings: ServerSettings) -> None:
    use_compilation_cache(settings.compilation_cache)
    try:
        server, port, storage, _ready, planning_executor, compute_process = await build_server(settings)
        await server.start()
    except (RuntimeError, OSError) as error:  # a port in use, a TLS file missing: one clear line
        sys.stderr.write(f"ard serve: cannot start on {settings.host}:{settings.port}: {error}\n")
        raise SystemExit(2) from None
    freeze_startup_heap("started")
    # One line that tools (and tests) can wait for.
    print(
        f"ard serving on {settings.host}:{port} (db {settings.db}, tls {'on' if settings.tls_cert else 'off'}, "
        f"auth {'on' if settings.tokens else 'off'}, executor {planning_executor.name}, "
        f"warm-up {', '.join(settings.warm_up) or 'none'})",
        flush=True,
    )
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    await stop.wait()
    if compute_process is not None:
        compute_process.stop_restarting()  # the calls in flight finish; none restarts it now
    await server.stop(grace=5)
    if compute_process is not None:
        compute_process.close()
    storage.close()
    shutdown = getattr(planning_executor, "shutdown", None)  # worker processes, a Ray cluster
    if shutdown is not None:
        shutdown()
