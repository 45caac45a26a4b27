"""Where the chunks of a planning batch run: on this machine or on a Ray cluster.

`plan_trajectories` cuts a batch into fixed-size chunks (`ard_pp.plan.chunk_plan`) and hands them
to an executor:

- `LocalExecutor` (the default) runs chunks from a thread pool (compiled XLA code releases the
  GIL); with several local JAX devices (GPUs, or host devices from
  `XLA_FLAGS=--xla_force_host_platform_device_count=N`) each chunk's batch axis is sharded over
  all of them with `jax.sharding`, so the same code uses 1 CPU, 8 host devices or 8 GPUs.
- `RayExecutor` (optional extra `ray`) fans the chunks out as Ray tasks. Each worker process keeps
  its jitted planners warm between tasks, and a task whose worker dies is retried.

Every part of the project that plans (evidence normalisers, acquisition, evaluation) goes through
`plan_trajectories`, on any world (each chunk is planned by `World.plan_chunk`), so
`set_default_executor` or `using_executor` moves all of it at once.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Protocol

import jax
import numpy as np

from ard_pp.env.base import World
from ard_pp.options import add_executor_arguments  # noqa: F401  (re-exported)

# One chunk: rows start:stop of the batch, run padded to `bucket` rows.
Chunk = tuple[int, int, int]
ChunkOutputs = list[np.ndarray]  # controls, states, features, violation counts; rows start:stop only


class Executor(Protocol):
    """Runs the chunks of one planning batch and returns their outputs in chunk order."""

    name: str

    @property
    def parallelism(self) -> int:
        """How many chunks run at once: the batch is split into this many pieces first."""
        ...

    def pieces_for(self, config) -> int:
        """How many pieces a batch planned with planner settings `config` is split into first."""
        ...

    def map_chunks(
        self,
        world: World,
        config,
        weights: np.ndarray,
        tasks: np.ndarray,
        chunks: Sequence[Chunk],
        on_chunk_done: Callable[[int], None] | None = None,
    ) -> list[ChunkOutputs]:
        """Plan every chunk of (weights (B, F), tasks (B, task_dim)); `on_chunk_done(index)` after each."""
        ...


def padded_rows(array: np.ndarray, start: int, stop: int, bucket: int) -> np.ndarray:
    """Rows start:stop of `array`, padded to `bucket` rows by repeating the last real row."""
    rows = array[start:stop]
    pad = np.repeat(array[stop - 1 : stop], bucket - (stop - start), axis=0)
    return np.concatenate([rows, pad])


def run_chunk(world: World, config, weights: np.ndarray, tasks: np.ndarray, rows: int, sharding=None) -> ChunkOutputs:
    """Plan one padded chunk (C rows) with the world's planner and return its first `rows` rows."""
    if sharding is not None:
        weights, tasks = jax.device_put(weights, sharding), jax.device_put(tasks, sharding)
    outputs = world.plan_chunk(config, weights, tasks)
    return [np.asarray(x)[:rows] for x in outputs]


class LocalExecutor:
    """Chunks from a thread pool on this machine, each sharded over all local JAX devices.

    Args:
      num_threads: chunks planned concurrently; None = the planner config's `num_threads`, else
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

    def pieces_for(self, config) -> int:
        # A planner's own thread count wins: it is how the highway presets were measured.
        return getattr(config, "num_threads", None) or self.parallelism

    def sharding(self):
        """The batch-axis sharding over all devices, or None with a single device."""
        if len(self.devices) == 1:
            return None
        mesh = jax.sharding.Mesh(np.array(self.devices), ("batch",))
        return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))

    def shard_bucket(self, bucket: int) -> int:
        """A bucket rounded up to a multiple of the device count (each device gets equal rows)."""
        count = len(self.devices)
        return -(-bucket // count) * count

    def map_chunks(self, world, config, weights, tasks, chunks, on_chunk_done=None):
        sharding = self.sharding()
        threads = min(self.num_threads or getattr(config, "num_threads", None) or self.parallelism, len(chunks))

        def run(index: int) -> ChunkOutputs:
            start, stop, bucket = chunks[index]
            bucket = self.shard_bucket(bucket)
            return run_chunk(
                world,
                config,
                padded_rows(weights, start, stop, bucket),
                padded_rows(tasks, start, stop, bucket),
                stop - start,
                sharding,
            )

        pool = ThreadPoolExecutor(max_workers=max(1, threads))
        try:
            futures = [pool.submit(run, index) for index in range(len(chunks))]
            outputs = []
            for index, future in enumerate(futures):
                outputs.append(future.result())
                if on_chunk_done is not None:
                    on_chunk_done(index)  # may raise to cancel: the chunks not started are dropped
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return outputs


# --- Ray ---------------------------------------------------------------------------------------

# Planner definitions unpickled in this (worker) process, by digest: the same object is reused for
# every task, so the jitted planner (keyed on the world and config objects) compiles once per worker.
_WORKER_PLANNERS: dict[str, tuple] = {}
_WORKER_LOCK = threading.Lock()


def _plan_chunk_on_worker(digest: str, definition: bytes, weights, tasks, rows: int, crash_marker: str | None):
    """The Ray task: plan one padded chunk in a worker process.

    `crash_marker` is for tests of fault tolerance: when given and the file does not exist yet,
    the worker creates it and dies, so the first attempt of this chunk is lost and Ray retries it.
    """
    if crash_marker is not None and not os.path.exists(crash_marker):
        with open(crash_marker, "w") as marker:
            marker.write(str(os.getpid()))
        os._exit(1)
    with _WORKER_LOCK:
        if digest not in _WORKER_PLANNERS:
            from ray import cloudpickle

            _WORKER_PLANNERS[digest] = cloudpickle.loads(definition)
        world, config = _WORKER_PLANNERS[digest]
    return run_chunk(world, config, weights, tasks, rows)


def import_ray():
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
      crash_first_attempt_dir: fault injection for tests: the first attempt of chunk 0 kills its
        worker (a marker file in this folder records that it happened).
    """

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        num_workers: int | None = None,
        max_retries: int = 3,
        init_kwargs: dict | None = None,
        crash_first_attempt_dir: str | None = None,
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
        self._definitions: dict[tuple, tuple[str, object]] = {}
        self.crash_first_attempt_dir = crash_first_attempt_dir

    @property
    def parallelism(self) -> int:
        return self.num_workers

    def pieces_for(self, config) -> int:
        return self.num_workers

    def _definition(self, world, config) -> tuple[str, object]:
        """(digest, object ref) of the pickled (world, config), put in the object store once."""
        key = (world, config)
        if key not in self._definitions:
            from ray import cloudpickle

            blob = cloudpickle.dumps((world, config))
            self._definitions[key] = (hashlib.sha256(blob).hexdigest(), self._ray.put(blob))
        return self._definitions[key]

    def map_chunks(self, world, config, weights, tasks, chunks, on_chunk_done=None):
        ray = self._ray
        digest, definition = self._definition(world, config)
        refs = []
        for index, (start, stop, bucket) in enumerate(chunks):
            marker = None
            if self.crash_first_attempt_dir is not None and index == 0:
                marker = os.path.join(self.crash_first_attempt_dir, f"crashed-{digest[:12]}-{start}")
            refs.append(
                self._task.remote(
                    digest,
                    definition,
                    padded_rows(weights, start, stop, bucket),
                    padded_rows(tasks, start, stop, bucket),
                    stop - start,
                    marker,
                )
            )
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
        return ray.get(refs)

    def shutdown(self) -> None:
        """Leave the cluster (and stop it if this executor started it)."""
        if self._ray.is_initialized():
            self._ray.shutdown()


# --- the process-wide default --------------------------------------------------------------------

_default: Executor | None = None


def default_executor() -> Executor:
    """The executor `plan_trajectories` uses when none is passed (a LocalExecutor until set)."""
    global _default
    if _default is None:
        _default = LocalExecutor()
    return _default


def set_default_executor(executor: Executor | None) -> None:
    """Route all planning in this process through `executor` (None: back to a LocalExecutor)."""
    global _default
    _default = executor


@contextlib.contextmanager
def using_executor(executor: Executor) -> Iterator[Executor]:
    """Plan through `executor` inside the block, then restore the previous default."""
    global _default
    previous = _default
    _default = executor
    try:
        yield executor
    finally:
        _default = previous


def make_executor(name: str, ray_address: str | None = None, num_workers: int | None = None) -> Executor:
    """An executor from command-line settings: "local" or "ray" (with an optional cluster address)."""
    if name == "local":
        return LocalExecutor(num_threads=num_workers)
    if name == "ray":
        return RayExecutor(address=ray_address, num_workers=num_workers)
    raise ValueError(f"unknown executor {name!r}; known: local, ray")


def configure_from_args(args) -> Executor:
    """Build the executor the options ask for and make it the process default."""
    executor = make_executor(args.executor, args.ray_address, args.workers)
    set_default_executor(executor)
    return executor
