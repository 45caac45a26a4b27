"""Session computations (updates and proposals) in a process of their own, below the server's priority.

Why a process and not the server's low-priority threads: XLA's CPU client runs every computation's
intra-op work on one shared pool of its own threads, at the priority they started with, so an
update's SIR step ran at the interactive plans' priority however low the thread that launched it.
With two participants answering and proposing without pause (no compilation left to wait for), the
studio's slider p95 went from 14 to 99-237 ms on a 2-core machine; with the same loops in a second
server whose every thread ran at nice 19 it was 23-27 ms (`benchmarks/bench_studio.py`). Here every
thread of the computing process, XLA's included, runs `nice` below the server.

The server keeps its sessions, storage and interactive plans. A call ships the session's snapshot
(`ard_pp_service.snapshots`: the state with its world by reference, which the server writes for
its storage anyway) and the request; the process resolves the world (kept warm between calls, so
its jitted planners are too), computes, and sends back the new snapshot (which the server then
stores as is) or the proposal. Progress comes back as it happens; a cancelled proposal stops at its
next progress report. Exceptions come back as themselves (the library's refusals keep their type,
so their status codes stay the same).

The process is started with the 'spawn' method when the server starts (a process that has started
JAX is never forked) and restarted when it dies; a call in flight when it died is retried once on
the new one (computations are functions of the snapshot and request, so retrying is safe). It exits
when the server does (its end of the pipe closes). Remote worlds (grpc://) compute on the server's
threads: their connection is the server's.
"""

from __future__ import annotations

import concurrent.futures
import itertools
import logging
import multiprocessing
import os
import pickle
import sys
import threading
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from multiprocessing.connection import Connection
from typing import Any

log = logging.getLogger(__name__)

MAX_WORLDS = 16  # worlds (name, active features) the process keeps warm
CANCEL_POLL_S = 0.1  # how often a waiting call looks at its cancel flag
START_TIMEOUT_S = 120.0  # the longest a call waits for a (re)started process to say it is ready


class ComputeProcessDied(RuntimeError):
    """The computing process ended while a call was in flight (twice in a row: not retried)."""


class RemoteError(RuntimeError):
    """An exception of the computing process that could not travel as itself (its repr is the message)."""


# --- in the computing process -------------------------------------------------------------------


class _Worlds:
    """(name, active features) -> world, the most recently used MAX_WORLDS kept (with their planners'
    jit caches)."""

    def __init__(self) -> None:
        self._worlds: OrderedDict[tuple[str, tuple[str, ...]], Any] = OrderedDict()
        self._lock = threading.Lock()

    def resolve(self, name: str, features: tuple[str, ...]) -> Any:
        from ard_pp.env import make_world

        key = (name, tuple(features))
        with self._lock:
            world = self._worlds.pop(key, None)
            if world is None:
                world = make_world(name, key[1] or None)
            self._worlds[key] = world
            while len(self._worlds) > MAX_WORLDS:
                self._worlds.popitem(last=False)
            return world


def _update(worlds: _Worlds, blob: bytes, version: int, spec: dict[str, Any], _progress: Any) -> tuple[bytes, Any]:
    """The new state's snapshot and its posterior's summary (`ard_pp_service.summaries`)."""
    from ard_pp.executors import LocalExecutor
    from ard_pp_service.schemas import UpdateSpec
    from ard_pp_service.session_compute import apply_update
    from ard_pp_service.snapshots import state_from_bytes, state_to_bytes
    from ard_pp_service.summaries import summary_rows

    state = state_from_bytes(blob, worlds.resolve, version)
    if state is None:
        raise RuntimeError(f"the session's snapshot at version {version} could not be read")
    new_state = apply_update(state, UpdateSpec(**spec), LocalExecutor())
    assert new_state.posterior is not None  # an update always infers one
    return state_to_bytes(new_state), summary_rows(new_state.posterior)


def _propose(worlds: _Worlds, blob: bytes, version: int, request: dict[str, Any], progress: Any) -> Any:
    from ard_pp import design
    from ard_pp.executors import LocalExecutor
    from ard_pp_service.snapshots import state_from_bytes

    state = state_from_bytes(blob, worlds.resolve, version)
    if state is None:
        raise RuntimeError(f"the session's snapshot at version {version} could not be read")
    return design.propose(state, progress=progress, executor=LocalExecutor(), **request)


_CALLS: dict[str, Callable[..., Any]] = {"update": _update, "propose": _propose}


def _dumped_error(error: BaseException) -> bytes:
    """`error` pickled, or a RemoteError with its repr where it does not pickle (or unpickle)."""
    try:
        blob = pickle.dumps(error)
        pickle.loads(blob)
        return blob
    except Exception:
        return pickle.dumps(RemoteError(repr(error)))


def _child_main(connection: Connection, nice: int, threads: int, log_level: int, compilation_cache: str | None) -> None:
    """The computing process: lower its priority before JAX starts a thread, then answer calls."""
    if nice > 0 and hasattr(os, "setpriority"):
        os.setpriority(os.PRIO_PROCESS, 0, min(19, os.getpriority(os.PRIO_PROCESS, 0) + nice))
    logging.basicConfig(
        level=log_level, stream=sys.stderr, format="%(asctime)s ard compute %(levelname)s %(name)s: %(message)s"
    )
    from ard_pp_service.errors import Cancelled

    if compilation_cache:  # the server's cache: what either compiled, the other loads
        from ard_pp.compilation_cache import enable_compilation_cache

        enable_compilation_cache(compilation_cache)
    import jax

    jax.numpy.zeros(1).block_until_ready()  # JAX's client and its threads, before the first call
    worlds = _Worlds()
    pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="ard-compute")
    send_lock = threading.Lock()
    cancels: dict[int, threading.Event] = {}

    def send(message: tuple[Any, ...]) -> None:
        with send_lock:
            connection.send_bytes(pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL))

    def run(call_id: int, kind: str, args: tuple[Any, ...]) -> None:
        cancel = cancels[call_id]

        def progress(done: int, total: int) -> None:
            if cancel.is_set():
                raise Cancelled("the client cancelled the proposal")
            send(("progress", call_id, done, total))

        try:
            result = _CALLS[kind](worlds, *args, progress)
            message: tuple[Any, ...] = ("result", call_id, pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL))
        except BaseException as error:  # every failure goes back to the server's caller
            message = ("error", call_id, _dumped_error(error))
        finally:
            cancels.pop(call_id, None)
        try:
            send(message)
        except OSError:  # the server has gone
            os._exit(0)

    send(("ready",))
    while True:
        try:
            message = pickle.loads(connection.recv_bytes())
        except (EOFError, OSError):  # the server closed its end or died: nothing is left to answer
            os._exit(0)
        if message[0] == "call":
            _, call_id, kind, args = message
            cancels[call_id] = threading.Event()
            pool.submit(run, call_id, kind, args)
        elif message[0] == "cancel" and message[1] in cancels:
            cancels[message[1]].set()
        elif message[0] == "exit":  # the server stops: calls in flight end with the process
            os._exit(0)


# --- in the server ------------------------------------------------------------------------------


class _Pending:
    def __init__(self, on_progress: Callable[[int, int], None] | None, cancel: threading.Event | None) -> None:
        self.future: Future[Any] = Future()
        self.on_progress = on_progress
        self.cancel = cancel
        self.cancel_sent = False


class _Child:
    """One started computing process: its pipe, its reader thread and its calls in flight."""

    def __init__(self, nice: int, threads: int, compilation_cache: str | None) -> None:
        context = multiprocessing.get_context("spawn")
        self.connection, child_end = context.Pipe(duplex=True)
        self.process = context.Process(
            target=_child_main,
            args=(child_end, nice, threads, logging.getLogger().getEffectiveLevel(), compilation_cache),
            name="ard-compute",
            daemon=True,
        )
        self.process.start()
        child_end.close()
        self.ready = threading.Event()
        self.dead = False
        self.pending: dict[int, _Pending] = {}
        self.lock = threading.Lock()
        threading.Thread(target=self._read, name="ard-compute-reader", daemon=True).start()

    def _read(self) -> None:
        while True:
            try:
                message = pickle.loads(self.connection.recv_bytes())
            except (EOFError, OSError):
                break
            kind = message[0]
            if kind == "ready":
                self.ready.set()
                continue
            pending = self.pending.get(message[1])
            if pending is None:
                continue
            if kind == "progress":
                if pending.on_progress is not None:
                    try:
                        pending.on_progress(message[2], message[3])
                    except Exception:  # a listener's failure must not stop the reader
                        log.exception("a progress listener failed")
                self.cancel_if_asked(message[1], pending)  # before the next report, not at the next poll
                continue
            self.pending.pop(message[1], None)
            try:
                value = pickle.loads(message[2])
            except Exception as error:  # a result class this side cannot load
                pending.future.set_exception(RemoteError(f"the computing process's answer did not load: {error!r}"))
                continue
            if kind == "result":
                pending.future.set_result(value)
            else:
                pending.future.set_exception(value)
        with self.lock:
            self.dead = True
            orphans, self.pending = list(self.pending.values()), {}
        self.ready.set()  # wake a caller waiting for a start that will never come
        for pending in orphans:
            pending.future.set_exception(ComputeProcessDied("the computing process ended during the call"))

    def cancel_if_asked(self, call_id: int, pending: _Pending) -> None:
        """Tell the process to stop call `call_id` once its caller cancelled it (once)."""
        if pending.cancel is not None and pending.cancel.is_set() and not pending.cancel_sent:
            pending.cancel_sent = True
            try:
                self.send(("cancel", call_id))
            except (ComputeProcessDied, OSError):
                pass  # the reader fails the call

    def send(self, message: tuple[Any, ...]) -> None:
        with self.lock:
            if self.dead:
                raise ComputeProcessDied("the computing process has ended")
            self.connection.send_bytes(pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL))

    def close(self) -> None:
        # Said, not left to the end of the pipe: closing it while the reader thread blocks on it
        # does not end the socket, so the process would not see the server go.
        try:
            self.send(("exit",))
        except (ComputeProcessDied, OSError):
            pass
        self.process.join(timeout=10)
        self.connection.close()
        if self.process.is_alive():
            self.process.kill()
            self.process.join(timeout=10)


class ComputeProcess:
    """The server's computing process (started at once, restarted when it dies).

    Args:
      nice: how much lower than the server its threads run (0-19; Linux and macOS).
      threads: calls computed at once (different sessions); the server's `--workers`.
      compilation_cache: JAX's persistent cache folder, shared with the server (None: none).
    """

    def __init__(self, nice: int, threads: int = 2, compilation_cache: str | None = None) -> None:
        self.nice, self.threads, self.compilation_cache = nice, threads, compilation_cache
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._closed = False
        self._child = _Child(nice, threads, compilation_cache)

    @property
    def pid(self) -> int | None:
        """The computing process's id (None before it started)."""
        return self._child.process.pid

    def _current(self) -> _Child:
        """The live child, restarted when the last one died."""
        with self._lock:
            if self._closed:
                raise ComputeProcessDied("the server is shutting down")
            if self._child.dead or not self._child.process.is_alive():
                code = self._child.process.exitcode
                log.warning("the computing process ended (exit code %s); starting a new one", code)
                self._child.close()
                self._child = _Child(self.nice, self.threads, self.compilation_cache)
            return self._child

    def call(
        self,
        kind: str,
        *args: Any,
        on_progress: Callable[[int, int], None] | None = None,
        cancel: threading.Event | None = None,
    ) -> Any:
        """Compute `kind` ("update" or "propose") on `args` in the process; blocks until done.

        Raises:
          whatever the computation raised there; ComputeProcessDied when the process ended during
          the call twice in a row.
        """
        for attempt in (1, 2):
            try:
                return self._call_once(kind, args, on_progress, cancel)
            except ComputeProcessDied:
                if attempt == 2 or (cancel is not None and cancel.is_set()):
                    raise
                log.warning("retrying a %s on a new computing process", kind)
        raise AssertionError("unreachable")

    def _call_once(
        self,
        kind: str,
        args: tuple[Any, ...],
        on_progress: Callable[[int, int], None] | None,
        cancel: threading.Event | None,
    ) -> Any:
        child = self._current()
        if not child.ready.wait(START_TIMEOUT_S) or child.dead:
            raise ComputeProcessDied(f"the computing process did not start within {START_TIMEOUT_S:.0f} s")
        call_id = next(self._ids)
        pending = _Pending(on_progress, cancel)
        child.pending[call_id] = pending
        try:
            child.send(("call", call_id, kind, args))
        except (ComputeProcessDied, OSError) as error:
            child.pending.pop(call_id, None)
            raise ComputeProcessDied(str(error)) from error
        child.cancel_if_asked(call_id, pending)  # cancelled already: said right behind the call
        while True:
            try:
                return pending.future.result(timeout=CANCEL_POLL_S)
            except concurrent.futures.TimeoutError:
                child.cancel_if_asked(call_id, pending)

    def close(self) -> None:
        """End the process (the calls in flight fail with ComputeProcessDied)."""
        with self._lock:
            self._closed = True
            self._child.close()
