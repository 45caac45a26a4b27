"""Where the chunks of a planning batch run: on this machine (threads or processes) or on a Ray cluster.

`plan_trajectories` cuts a batch into fixed-size chunks (`ard_pp.plan.chunk_plan`) and hands them
to an executor:

- `LocalExecutor` (used when none is given) runs chunks from a thread pool (compiled XLA code
  releases the GIL); with several local JAX devices (GPUs, or host devices from
  `XLA_FLAGS=--xla_force_host_platform_device_count=N`) each chunk's batch axis is sharded over
  all of them with `jax.sharding`, so the same code uses 1 CPU, 8 host devices or 8 GPUs.
- `RayExecutor` (optional extra `ray`) fans the chunks out as Ray tasks. Each worker process keeps
  its jitted planners warm between tasks, and a task whose worker dies is retried.
- `ard_pp.process_executor.ProcessExecutor` plans the chunks in worker processes of this machine
  at a lower CPU priority, so a server's own small interactive plans are not queued behind them.

An executor is a value passed explicitly: every function that plans (`plan_trajectories`,
`plan_product`, evidence normalisers, acquisition, evaluation, the `ard_pp.design` steps and the
experiment runner) takes `executor=`; without one, a fresh `LocalExecutor()` plans. Nothing here
is process-wide: `set_default_executor` and `using_executor` are deprecated shims (one release)
that store into a `contextvars.ContextVar`, which new threads do not inherit.

This module does not import `ard_pp.plan`; `ard_pp.plan` imports it.
"""

from __future__ import annotations

import argparse
import contextlib
import contextvars
import dataclasses
import functools
import hashlib
import os
import threading
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Protocol

import jax
import numpy as np
from numpy.typing import NDArray

from ard_pp.env.base import HostOrDeviceArray, World

# One chunk: rows start:stop of the batch, run padded to `bucket` rows.
Chunk = tuple[int, int, int]
ChunkOutputs = list[NDArray[Any]]  # controls, states, features, violation counts; rows start:stop only


class Executor(Protocol):
    """Runs the chunks of one planning batch and returns their outputs in chunk order."""

    name: str

    @property
    def parallelism(self) -> int:
        """How many chunks run at once: the batch is split into this many pieces first."""
        ...

    def pieces_for(self, planner: Any) -> int:
        """How many pieces a batch planned with the planner settings `planner` is split into first."""
        ...

    def map_chunks(
        self,
        world: World,
        planner: Any,
        weights: NDArray[Any],
        tasks: NDArray[Any],
        chunks: Sequence[Chunk],
        on_chunk_done: Callable[[int], None] | None = None,
    ) -> list[ChunkOutputs]:
        """Plan every chunk of (weights (B, F), tasks (B, task_dim)); `on_chunk_done(index)` after each."""
        ...


def padded_rows(array: NDArray[Any], start: int, stop: int, bucket: int) -> NDArray[Any]:
    """Rows start:stop of `array`, padded to `bucket` rows by repeating the last real row."""
    rows = array[start:stop]
    pad = np.repeat(array[stop - 1 : stop], bucket - (stop - start), axis=0)
    return np.concatenate([rows, pad])


def run_chunk(
    world: World,
    planner: Any,
    weights: HostOrDeviceArray,
    tasks: HostOrDeviceArray,
    rows: int,
    sharding: jax.sharding.Sharding | None = None,
) -> ChunkOutputs:
    """Plan one padded chunk (C rows) with the world's planner and return its first `rows` rows."""
    if sharding is not None:
        weights, tasks = jax.device_put(weights, sharding), jax.device_put(tasks, sharding)
    outputs = world.plan_chunk(planner, weights, tasks)
    return [np.asarray(x)[:rows] for x in outputs]


class LocalExecutor:
    """Chunks from a thread pool on this machine, each sharded over all local JAX devices.

    Args:
      num_threads: chunks planned concurrently; None = the planner's `num_threads`, else
        one per CPU core (XLA runs one small chunk on one core).
      devices: the devices to shard over (default: `jax.local_devices()`).
    """

    name = "local"

    def __init__(self, num_threads: int | None = None, devices: Sequence[jax.Device] | None = None):
        if num_threads is not None and num_threads < 1:
            raise ValueError(f"num_threads must be >= 1 or None, got {num_threads}")
        self.num_threads = num_threads
        self._devices = tuple(devices) if devices is not None else None

    @property
    def devices(self) -> tuple[jax.Device, ...]:
        return self._devices or tuple(jax.local_devices())

    @property
    def parallelism(self) -> int:
        return self.num_threads or os.cpu_count() or 1

    def pieces_for(self, planner: Any) -> int:
        # A planner's own thread count wins: it is how the highway presets were measured.
        pieces: int = getattr(planner, "num_threads", None) or self.parallelism
        return pieces

    def sharding(self) -> jax.sharding.NamedSharding | None:
        """The batch-axis sharding over all devices, or None with a single device."""
        if len(self.devices) == 1:
            return None
        mesh = jax.sharding.Mesh(np.array(self.devices), ("batch",))
        # PartitionSpec's constructor is unannotated in JAX; this is the part of its signature used here.
        partition_spec: Callable[[str], jax.sharding.PartitionSpec] = jax.sharding.PartitionSpec
        return jax.sharding.NamedSharding(mesh, partition_spec("batch"))

    def shard_bucket(self, bucket: int) -> int:
        """A bucket rounded up to a multiple of the device count (each device gets equal rows)."""
        count = len(self.devices)
        return -(-bucket // count) * count

    def map_chunks(
        self,
        world: World,
        planner: Any,
        weights: NDArray[Any],
        tasks: NDArray[Any],
        chunks: Sequence[Chunk],
        on_chunk_done: Callable[[int], None] | None = None,
    ) -> list[ChunkOutputs]:
        sharding = self.sharding()
        threads = min(self.num_threads or getattr(planner, "num_threads", None) or self.parallelism, len(chunks))

        def run(index: int) -> ChunkOutputs:
            start, stop, bucket = chunks[index]
            bucket = self.shard_bucket(bucket)
            return run_chunk(
                world,
                planner,
                padded_rows(weights, start, stop, bucket),
                padded_rows(tasks, start, stop, bucket),
                stop - start,
                sharding,
            )

        pool = ThreadPoolExecutor(max_workers=max(1, threads))
        try:
            futures = [pool.submit(run, index) for index in range(len(chunks))]
            outputs: list[ChunkOutputs] = []
            for index, future in enumerate(futures):
                outputs.append(future.result())
                if on_chunk_done is not None:
                    on_chunk_done(index)  # may raise to cancel: the chunks not started are dropped
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return outputs


# --- Ray ---------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Definition:
    """A pickled (world, planner), equal to another of the same digest (the blob is not hashed)."""

    digest: str
    blob: bytes = dataclasses.field(compare=False, repr=False)


@functools.lru_cache(maxsize=16)
def _unpickled(definition: _Definition) -> tuple[World, Any]:
    """The planner definition of this digest, unpickled once per (worker) process: the same objects
    serve every chunk, so the jitted planner (keyed on the world and its planner) compiles once per worker.
    Bounded, so a long-lived worker serving many worlds does not keep them all."""
    from ray import cloudpickle

    loaded: tuple[World, Any] = cloudpickle.loads(definition.blob)
    return loaded


_UNPICKLE_LOCK = threading.Lock()  # two threads of one worker unpickle a new definition once, not twice


def _plan_chunk_on_worker(
    digest: str, definition: bytes, weights: NDArray[Any], tasks: NDArray[Any], rows: int
) -> ChunkOutputs:
    """The Ray task: plan one padded chunk in a worker process."""
    with _UNPICKLE_LOCK:
        world, planner = _unpickled(_Definition(digest, definition))
    return run_chunk(world, planner, weights, tasks, rows)


def import_ray() -> Any:
    """The `ray` module, or an ImportError that says how to install it."""
    try:
        import ray
    except ImportError as error:
        raise ImportError(
            "the Ray executor needs Ray, an optional extra: pip install 'ard-pp[ray]' (or pip install ray)"
        ) from error
    return ray


class RayExecutor:
    """Chunks as Ray tasks on a Ray cluster (a local one when `address` is None).

    Args:
      address: the cluster to join ("auto", "ray://host:10001", ...); None starts a local cluster
        unless Ray is already initialised in this process.
      num_workers: chunks in flight at once; None = the cluster's CPU count.
      max_retries: how often a chunk whose worker died is retried.
      init_kwargs: more keyword arguments for `ray.init` (e.g. num_cpus for a local cluster).
    """

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        num_workers: int | None = None,
        max_retries: int = 3,
        init_kwargs: dict[str, Any] | None = None,
    ):
        ray = import_ray()
        self._ray = ray
        self._owns_cluster = False
        if not ray.is_initialized():
            options = {"include_dashboard": False, "log_to_driver": False, **(init_kwargs or {})}
            ray.init(address=address, **options)
            self._owns_cluster = address is None
        self.address = address
        self.num_workers = num_workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._task = ray.remote(num_cpus=1, max_retries=max_retries)(_plan_chunk_on_worker)
        self._definitions: dict[tuple[World, Any], tuple[str, object]] = {}

    @property
    def parallelism(self) -> int:
        return self.num_workers

    def pieces_for(self, planner: Any) -> int:
        return self.num_workers

    def _definition(self, world: World, planner: Any) -> tuple[str, object]:
        """(digest, object ref) of the pickled (world, planner), put in the object store once."""
        key = (world, planner)
        if key not in self._definitions:
            from ray import cloudpickle

            # Ray's vendored cloudpickle is unannotated; `dumps` returns the pickle's bytes.
            dumps: Callable[[object], bytes] = cloudpickle.dumps
            blob = dumps((world, planner))
            self._definitions[key] = (hashlib.sha256(blob).hexdigest(), self._ray.put(blob))
        return self._definitions[key]

    def map_chunks(
        self,
        world: World,
        planner: Any,
        weights: NDArray[Any],
        tasks: NDArray[Any],
        chunks: Sequence[Chunk],
        on_chunk_done: Callable[[int], None] | None = None,
    ) -> list[ChunkOutputs]:
        ray = self._ray
        digest, definition = self._definition(world, planner)
        refs = [
            self._task.remote(
                digest,
                definition,
                padded_rows(weights, start, stop, bucket),
                padded_rows(tasks, start, stop, bucket),
                stop - start,
            )
            for start, stop, bucket in chunks
        ]
        index_of = {ref: index for index, ref in enumerate(refs)}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                if on_chunk_done is not None:
                    on_chunk_done(index_of[done[0]])  # may raise to cancel the rest
        except BaseException:
            for ref in pending:
                ray.cancel(ref)
            raise
        outputs: list[ChunkOutputs] = ray.get(refs)
        return outputs

    def shutdown(self) -> None:
        """Leave the cluster (and stop it if this executor started it)."""
        if self._ray.is_initialized():
            self._ray.shutdown()


# --- choosing the executor ----------------------------------------------------------------------

# Only the deprecated shims below write this; `resolve_executor` reads it when no executor is
# passed. A ContextVar, not a module global: each thread and asyncio task sees its own value, and
# a new thread (a thread pool's worker, a server's compute thread) starts from the default (None)
# unless the work is submitted with `contextvars.copy_context().run`.
_DEPRECATED_DEFAULT: contextvars.ContextVar[Executor | None] = contextvars.ContextVar(
    "ard_pp_deprecated_default_executor", default=None
)

_SHIM_WARNING = (
    "{name} is deprecated and will be removed in the next release: pass executor=... to the planning "
    "functions (plan_trajectories, design.update/propose/evaluate, run_experiment, ...) instead. It only "
    "affects the current thread or asyncio task (a contextvars.ContextVar), not threads started elsewhere."
)


def resolve_executor(executor: Executor | None = None) -> Executor:
    """The executor a planning call uses: `executor` when given; else the one a deprecated
    `set_default_executor` / `using_executor` set in this context; else a fresh `LocalExecutor()`."""
    if executor is not None:
        return executor
    deprecated = _DEPRECATED_DEFAULT.get()
    return deprecated if deprecated is not None else LocalExecutor()


def default_executor() -> Executor:
    """Deprecated: what `plan_trajectories` uses without `executor=` (see `resolve_executor`)."""
    warnings.warn(_SHIM_WARNING.format(name="default_executor"), DeprecationWarning, stacklevel=2)
    return resolve_executor(None)


def set_default_executor(executor: Executor | None) -> None:
    """Deprecated: plan through `executor` when no executor is passed, in this context only.

    Stores into a `contextvars.ContextVar`: threads started afterwards (thread pools, a server's
    compute threads) do not see it. Pass `executor=` explicitly instead.
    """
    warnings.warn(_SHIM_WARNING.format(name="set_default_executor"), DeprecationWarning, stacklevel=2)
    _DEPRECATED_DEFAULT.set(executor)


@contextlib.contextmanager
def using_executor(executor: Executor) -> Iterator[Executor]:
    """Deprecated: plan through `executor` inside the block when no executor is passed.

    Same ContextVar caveat as `set_default_executor`: work handed to other threads inside the
    block does not see it. Pass `executor=` explicitly instead.
    """
    warnings.warn(_SHIM_WARNING.format(name="using_executor"), DeprecationWarning, stacklevel=3)
    token = _DEPRECATED_DEFAULT.set(executor)
    try:
        yield executor
    finally:
        _DEPRECATED_DEFAULT.reset(token)


def make_executor(
    name: str,
    ray_address: str | None = None,
    num_workers: int | None = None,
    nice: int | None = None,
    compilation_cache: str | None = None,
    warm_up: Sequence[str] = (),
) -> Executor:
    """An executor from command-line settings: "local", "ray" (with an optional cluster address) or
    "processes" (`ard_pp.process_executor`: worker processes `nice` below this one (None: its
    default), with JAX's persistent cache in `compilation_cache`, each compiling the `warm_up` worlds
    when it starts)."""
    if name == "local":
        return LocalExecutor(num_threads=num_workers)
    if name == "ray":
        return RayExecutor(address=ray_address, num_workers=num_workers)
    if name == "processes":
        from ard_pp.process_executor import DEFAULT_NICE, ProcessExecutor

        return ProcessExecutor(
            num_workers,
            DEFAULT_NICE if nice is None else nice,
            compilation_cache=compilation_cache,
            warm_up=warm_up,
        )
    raise ValueError(f"unknown executor {name!r}; known: local, ray, processes")


def executor_from_args(args: argparse.Namespace) -> Executor:
    """The executor the `--executor`, `--ray-address` and `--workers` options ask for
    (`ard_pp.options.add_executor_arguments`); pass it on explicitly."""
    return make_executor(args.executor, args.ray_address, args.workers)


def configure_from_args(args: argparse.Namespace) -> Executor:
    """Deprecated: `executor_from_args`, also stored as the (context-local) default."""
    warnings.warn(_SHIM_WARNING.format(name="configure_from_args"), DeprecationWarning, stacklevel=2)
    executor = executor_from_args(args)
    _DEPRECATED_DEFAULT.set(executor)
    return executor
