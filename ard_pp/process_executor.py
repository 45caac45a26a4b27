"""Chunks in worker processes of this machine, at a lower CPU priority: `ProcessExecutor`.

A server that answers interactive calls (a plan per slider release, ~2 ms) while proposals and
updates plan thousands of pairs cannot keep the two apart inside one process: XLA's intra-op thread
pool is shared and first-come first-served, so a small plan waits behind the big ones. Planning the
big batches here, in processes the operating system schedules below the server
(`nice` below the thread that made the executor), leaves the server's own threads the cores whenever they have work.

- Workers are started with the 'spawn' method (a process that has started JAX is never forked),
  at once, and kept: each keeps the worlds and jitted planners it has seen warm between chunks.
- A (world, planner) is shipped as a pickled world plus the planner's preset name (presets hold
  optax transforms, which are closures; the worker takes the same module-level preset object, so
  its jit cache keys match); the worker unpickles each world once (cached by the pickle's digest).
  A planner that is no preset is pickled too; a world or planner that does not pickle, or that a
  worker cannot rebuild, plans in this process instead (a LocalExecutor; logged once). Remote
  worlds cut their batches themselves and never reach an executor.
- One worker per core by default, each planning one chunk at a time; OpenMP/BLAS pools get one
  thread. XLA's own threads are left as JAX sets them unless `threads_per_worker` is 1: its
  flags are part of JAX's persistent-cache key, so with the server's flags a worker loads what the
  server (or an earlier start) compiled instead of compiling anew, and the workers' low priority
  already keeps their threads off the cores the server's own threads want.
- A worker that dies breaks the pool: it is replaced (all workers restart) and every chunk then in
  flight is retried once on the new pool.
- With `compilation_cache`, workers store and load compiled planners there (JAX's persistent
  cache), so the second worker, and later starts, load what the first compiled.
- It is meant for CPU servers: on a GPU every worker is one more JAX client of the same device
  (none preallocates its memory), and the device, not the CPU priority, decides who goes first.
"""

from __future__ import annotations

import concurrent.futures
import functools
import hashlib
import logging
import multiprocessing
import os
import pickle
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, NamedTuple

from numpy.typing import NDArray

from ard_pp.env.base import World
from ard_pp.executors import Chunk, ChunkOutputs, LocalExecutor, padded_rows, run_chunk

log = logging.getLogger(__name__)

DEFAULT_NICE = 10  # how much lower than the creating process workers run (0-19; 10: a tenth of the weight)
READY_TIMEOUT_S = 600.0  # the longest `wait_ready` waits for the workers' start and warm-up
_PARENT_POLL_S = 1.0  # how often a worker checks that the process that started it is alive


class Shipped(NamedTuple):
    """A (world, planner) as sent to the workers: the pickled world, its digest (the workers' cache
    key), and the planner as its preset name (`preset`) or pickled (`planner_blob`)."""

    digest: str
    world_blob: bytes
    preset: str | None
    planner_blob: bytes | None


# --- in the worker process ----------------------------------------------------------------------


def _worker_start(
    niceness: int,
    threads: int | None,
    compilation_cache: str | None,
    parent: int,
    warm_up: tuple[str, ...],
    ready: Any,
    log_level: int | None,
) -> None:
    """The initializer of every worker: set its priority (`niceness`), size its BLAS/OpenMP pools to
    `threads` (None: one thread) and, for 1, run XLA single-threaded (set before JAX's CPU backend
    starts: nothing has planned in this fresh process yet; otherwise XLA's threads are JAX's), watch
    for the parent's death, warm up the named worlds, then say it is ready (`ready`: a semaphore).
    `log_level`: the level to log at to stderr, as the parent does (None: the parent logs nowhere)."""
    if log_level is not None:
        logging.basicConfig(level=log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    # Absolute, not os.nice: a worker started later (replacing a dead one) is spawned by whichever
    # thread found the pool broken, perhaps a server's lowered compute thread, whose niceness it inherits.
    if os.getpriority(os.PRIO_PROCESS, 0) != niceness:
        try:
            os.setpriority(os.PRIO_PROCESS, 0, niceness)
        except PermissionError:  # above the wanted priority already: raising it needs privileges
            log.debug("worker %d keeps niceness %d", os.getpid(), os.getpriority(os.PRIO_PROCESS, 0))
    if threads == 1:  # XLA:CPU has a switch for its intra-op pool, not a size
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_cpu_multi_thread_eigen=false".strip()
    for variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[variable] = str(threads or 1)
    # On a GPU, the workers and the server share it: none may take most of its memory up front.
    os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    if compilation_cache:
        from ard_pp.compilation_cache import enable_compilation_cache

        enable_compilation_cache(compilation_cache)
    threading.Thread(target=_exit_with_parent, args=(parent,), name="ard-worker-watch", daemon=True).start()
    try:
        for name in warm_up:
            _warm_up_world(name)
    except Exception:  # a failed warm-up costs speed, never service
        log.exception("worker %d: warm-up failed", os.getpid())
    finally:
        ready.release()


def _exit_with_parent(parent: int) -> None:
    """End this worker when the process that started it is gone (even killed: no clean shutdown)."""
    while os.getppid() == parent:
        time.sleep(_PARENT_POLL_S)
    os._exit(0)


def _warm_up_world(name: str) -> None:
    """Compile the default planner of installed world `name` as the server's warm-up does: its
    initial environments under w* (or unit weights)."""
    import numpy as np

    from ard_pp.env import has_true_weights, make_world, true_weight_vector
    from ard_pp.plan import plan_trajectories

    started = time.perf_counter()
    world = make_world(name)
    tasks = world.initial_tasks()
    weights = true_weight_vector(world) if has_true_weights(world) else np.ones(len(world.features), np.float32)
    executor = LocalExecutor(num_threads=1)
    plan_trajectories(np.tile(weights, (len(tasks), 1)), tasks, None, world, executor=executor)
    seconds = time.perf_counter() - started
    name_of_planner = world.default_planner.name
    log.info("worker %d: %s planner of world %s ready in %.1f s", os.getpid(), name_of_planner, name, seconds)


@functools.lru_cache(maxsize=16)
def _unpickled(digest: str, world_blob: bytes) -> World:
    """The world of this digest, unpickled once per worker, so every chunk gets the same object
    (bounded: a long-lived worker serving many worlds does not keep them all)."""
    world: World = pickle.loads(world_blob)
    return world


class CannotUnpickle(Exception):
    """A worker could not rebuild a shipped world or planner (its module does not import there)."""


def _plan_in_worker(shipped: Shipped, weights: NDArray[Any], tasks: NDArray[Any], rows: int) -> ChunkOutputs:
    """One padded chunk, planned in a worker process (its first `rows` rows)."""
    try:
        world = _unpickled(shipped.digest, shipped.world_blob)
        if shipped.preset is not None:
            planner = world.planner_presets[shipped.preset]
        else:
            assert shipped.planner_blob is not None
            planner = pickle.loads(shipped.planner_blob)
    except (ImportError, AttributeError, KeyError, pickle.UnpicklingError) as error:
        raise CannotUnpickle(f"{type(error).__name__}: {error}") from None
    return run_chunk(world, planner, weights, tasks, rows)


def _worker_pid() -> int:
    return os.getpid()


# --- in the planning process --------------------------------------------------------------------


def ship(world: World, planner: Any) -> Shipped | None:
    """(world, planner) as the workers take it, or None where either does not pickle."""
    try:
        world_blob = pickle.dumps(world)
        presets = world.planner_presets
        name = getattr(planner, "name", None)
        if isinstance(name, str) and name in presets and presets[name] == planner:
            return Shipped(hashlib.sha256(world_blob).hexdigest(), world_blob, name, None)
        planner_blob = pickle.dumps(planner)
    except (pickle.PicklingError, AttributeError, TypeError):
        return None
    return Shipped(hashlib.sha256(world_blob).hexdigest(), world_blob, None, planner_blob)


class ProcessExecutor:
    """Chunks in `num_workers` spawned worker processes at priority `nice` below this one.

    Args:
      num_workers: worker processes, each planning one chunk at a time; None = one per CPU core.
      nice: how much lower the workers' CPU priority is (added to this process's niceness; 0-19).
      threads_per_worker: threads of each worker's OpenMP/BLAS pools; 1 also runs its XLA
        computations on one thread (`--xla_cpu_multi_thread_eigen=false` in XLA_FLAGS, so the
        workers compile their own programs; XLA:CPU has no flag for its pool's size, so n > 1
        leaves XLA as JAX sets it); None: one BLAS thread, XLA as JAX sets it, the server's flags.
      compilation_cache: a folder for JAX's persistent cache in the workers (None: none).
      warm_up: installed worlds whose default planner each worker compiles when it starts
        (`wait_ready` waits for it).
    """

    name = "processes"

    def __init__(
        self,
        num_workers: int | None = None,
        nice: int = DEFAULT_NICE,
        threads_per_worker: int | None = None,
        compilation_cache: str | None = None,
        warm_up: Sequence[str] = (),
    ) -> None:
        if num_workers is not None and num_workers < 1:
            raise ValueError(f"num_workers must be >= 1 or None, got {num_workers}")
        if not 0 <= nice <= 19:
            raise ValueError(f"nice must be in [0, 19], got {nice}")
        if threads_per_worker is not None and threads_per_worker < 1:
            raise ValueError(f"threads_per_worker must be >= 1, got {threads_per_worker}")
        self.num_workers = num_workers or os.cpu_count() or 1
        self.nice = nice
        # The workers' niceness: `nice` below the thread making the executor, whichever thread starts them.
        self._niceness = min(19, os.getpriority(os.PRIO_PROCESS, 0) + nice)
        self.threads_per_worker = threads_per_worker
        self.compilation_cache = compilation_cache
        self.warm_up = tuple(warm_up)
        self._context = multiprocessing.get_context("spawn")
        self._lock = threading.Lock()  # guards the pool's replacement and the shipped definitions
        self._shipped: dict[tuple[World, Any], Shipped | None] = {}
        self._planned_buckets: set[tuple[str, str | None, bytes | None, int]] = set()  # (world, planner, bucket)
        self._fallback = LocalExecutor()
        self._closed = False
        self._pool, self._ready = self._start_pool()

    @property
    def parallelism(self) -> int:
        return self.num_workers

    def pieces_for(self, planner: Any) -> int:
        return self.num_workers

    def _start_pool(self) -> tuple[ProcessPoolExecutor, Any]:
        """A new pool with all its workers started now (each one's warm-up then runs)."""
        ready = self._context.Semaphore(0)
        root = logging.getLogger()
        log_level = root.getEffectiveLevel() if root.handlers else None
        pool = ProcessPoolExecutor(
            max_workers=self.num_workers,
            mp_context=self._context,
            initializer=_worker_start,
            initargs=(
                self._niceness,
                self.threads_per_worker,
                self.compilation_cache,
                os.getpid(),
                self.warm_up,
                ready,
                log_level,
            ),
        )
        # A spawn pool starts a worker per submitted call while none is idle: these start them all.
        for _ in range(self.num_workers):
            pool.submit(_worker_pid)
        return pool, ready

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> bool:
        """Block until every worker has started and warmed up; False if that took over `timeout_s`."""
        with self._lock:
            ready, count = self._ready, self.num_workers
        deadline = time.monotonic() + timeout_s
        for _ in range(count):
            if not ready.acquire(timeout=max(0.0, deadline - time.monotonic())):
                return False
        for _ in range(count):  # leave the count for a later caller
            ready.release()
        return True

    def worker_pids(self) -> list[int]:
        """The process ids of the current workers (the pool's own table: a private attribute)."""
        with self._lock:
            processes: dict[int, Any] = getattr(self._pool, "_processes", None) or {}
            return sorted(processes)

    def _definition(self, world: World, planner: Any) -> Shipped | None:
        key = (world, planner)
        with self._lock:
            if key not in self._shipped:
                self._shipped[key] = shipped = ship(world, planner)
                if shipped is None:
                    log.warning("world %s or its planner does not pickle: it plans in this process", world.name)
            return self._shipped[key]

    def _replace(self, broken: ProcessPoolExecutor) -> ProcessPoolExecutor:
        """The pool to use after `broken` failed: a new one (once, whichever thread sees it first)."""
        with self._lock:
            if self._closed:
                raise RuntimeError("the process executor is shut down")
            if self._pool is broken:
                log.warning("a planning worker died: starting new workers and retrying its chunks")
                broken.shutdown(wait=False, cancel_futures=True)
                self._pool, self._ready = self._start_pool()
            return self._pool

    def _submit(
        self, pool: ProcessPoolExecutor, shipped: Shipped, job: tuple[NDArray[Any], NDArray[Any], int]
    ) -> tuple[ProcessPoolExecutor, Future[ChunkOutputs]]:
        """Submit one chunk, to a new pool if `pool` is already broken."""
        try:
            return pool, pool.submit(_plan_in_worker, shipped, *job)
        except BrokenProcessPool:
            pool = self._replace(pool)
            return pool, pool.submit(_plan_in_worker, shipped, *job)

    def map_chunks(
        self,
        world: World,
        planner: Any,
        weights: NDArray[Any],
        tasks: NDArray[Any],
        chunks: Sequence[Chunk],
        on_chunk_done: Callable[[int], None] | None = None,
    ) -> list[ChunkOutputs]:
        shipped = self._definition(world, planner)
        if shipped is not None:
            try:
                return self._map_in_workers(shipped, weights, tasks, chunks, on_chunk_done)
            except CannotUnpickle as error:
                log.warning("world %s cannot be rebuilt in a worker (%s): it plans in this process", world.name, error)
                with self._lock:
                    self._shipped[(world, planner)] = None
        return self._fallback.map_chunks(world, planner, weights, tasks, chunks, on_chunk_done)

    def _map_in_workers(
        self,
        shipped: Shipped,
        weights: NDArray[Any],
        tasks: NDArray[Any],
        chunks: Sequence[Chunk],
        on_chunk_done: Callable[[int], None] | None,
    ) -> list[ChunkOutputs]:
        jobs = [
            (padded_rows(weights, start, stop, bucket), padded_rows(tasks, start, stop, bucket), stop - start)
            for start, stop, bucket in chunks
        ]
        # A bucket no worker has planned yet goes first, alone: one worker compiles it (and stores it
        # in the persistent cache) while the others wait, instead of each compiling it at once.
        firsts: dict[tuple[str, str | None, bytes | None, int], int] = {}
        with self._lock:
            pool = self._pool
            for index, (_, _, bucket) in enumerate(chunks):
                key = (shipped.digest, shipped.preset, shipped.planner_blob, bucket)
                if key not in self._planned_buckets:
                    firsts.setdefault(key, index)
        outputs: list[ChunkOutputs | None] = [None] * len(jobs)
        index_of: dict[Future[ChunkOutputs], int] = {}
        retried: set[int] = set()
        waves = [sorted(firsts.values()), [i for i in range(len(jobs)) if i not in firsts.values()]]
        for wave in waves:
            for index in wave:
                pool, future = self._submit(pool, shipped, jobs[index])
                index_of[future] = index
            pool = self._collect(pool, shipped, jobs, index_of, retried, outputs, on_chunk_done)
            with self._lock:
                self._planned_buckets.update(firsts)
        return [output for output in outputs if output is not None]

    def _collect(
        self,
        pool: ProcessPoolExecutor,
        shipped: Shipped,
        jobs: list[tuple[NDArray[Any], NDArray[Any], int]],
        index_of: dict[Future[ChunkOutputs], int],
        retried: set[int],
        outputs: list[ChunkOutputs | None],
        on_chunk_done: Callable[[int], None] | None,
    ) -> ProcessPoolExecutor:
        """Wait for the submitted chunks (`index_of`, emptied), storing each one's outputs, retrying
        once a chunk whose worker died; returns the pool in use after that."""
        pending = set(index_of)
        try:
            while pending:
                done, pending = concurrent.futures.wait(pending, return_when=concurrent.futures.FIRST_COMPLETED)
                for future in done:
                    index = index_of[future]
                    try:
                        outputs[index] = future.result()
                    except BrokenProcessPool:
                        if index in retried:
                            raise
                        retried.add(index)  # its worker died: once more, on new workers
                        pool, again = self._submit(self._replace(pool), shipped, jobs[index])
                        index_of[again] = index
                        pending.add(again)
                        continue
                    if on_chunk_done is not None:
                        on_chunk_done(index)  # may raise to cancel: the chunks not started are dropped
        except BaseException:
            for future in pending:
                future.cancel()
            raise
        index_of.clear()
        return pool

    def shutdown(self) -> None:
        """Stop the workers (chunks not yet started are dropped); idempotent."""
        with self._lock:
            self._closed = True
            pool = self._pool
        pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> ProcessExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()
