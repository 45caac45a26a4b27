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
import signal
import sys
import threading
import traceback
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any

from ard_pp_service.interactive_first import Hold

if TYPE_CHECKING:  # not imported before the process lowers itself: gRPC starts threads on import
    from ard_pp_service.worlds import WorldCatalog

log = logging.getLogger(__name__)

CANCEL_POLL_S = 0.1  # how often a waiting call looks at its cancel flag
START_TIMEOUT_S = 120.0  # the longest a call waits for a (re)started process to say it is ready


class ComputeProcessDied(RuntimeError):
    """The computing process ended while a call was in flight (twice in a row: not retried)."""


class RemoteError(RuntimeError):
    """An exception of the computing process that could not travel as itself (its repr is the message)."""


# --- in the computing process -------------------------------------------------------------------


def _update(
    worlds: WorldCatalog, executor: Any, blob: bytes, version: int, spec: dict[str, Any], _progress: Any
) -> tuple[bytes, Any]:
    """The new state's snapshot and its posterior's summary (`ard_pp_service.summaries`)."""
    from ard_pp_service.schemas import UpdateSpec
    from ard_pp_service.session_compute import apply_update
    from ard_pp_service.snapshots import state_from_bytes, state_to_bytes
    from ard_pp_service.summaries import summary_rows

    state = state_from_bytes(blob, worlds.resolve, version)
    if state is None:
        raise RuntimeError(f"the session's snapshot at version {version} could not be read")
    new_state = apply_update(state, UpdateSpec(**spec), executor)
    assert new_state.posterior is not None  # an update always infers one
    return state_to_bytes(new_state), summary_rows(new_state.posterior)


def _propose(
    worlds: WorldCatalog, executor: Any, blob: bytes, version: int, request: dict[str, Any], progress: Any
) -> Any:
    from ard_pp import design
    from ard_pp_service.snapshots import state_from_bytes

    state = state_from_bytes(blob, worlds.resolve, version)
    if state is None:
        raise RuntimeError(f"the session's snapshot at version {version} could not be read")
    return design.propose(state, progress=progress, executor=executor, **request)


_CALLS: dict[str, Callable[..., Any]] = {"update": _update, "propose": _propose}


def _dumped_error(error: BaseException) -> bytes:
    """`error` pickled, or a RemoteError with its repr where it does not pickle (or unpickle)."""
    try:
        blob = pickle.dumps(error)
        pickle.loads(blob)
        return blob
    except Exception:
        return pickle.dumps(RemoteError(repr(error)))


def _die_with_parent(parent: int) -> None:
    """Be sent SIGCONT when the server dies (Linux): a process it had held stopped
    (`ard_pp_service.interactive_first`) must go on to read the end of its pipe and exit."""
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGCONT), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl in this libc: the orphaned group's SIGCONT remains
            pass
    if os.getppid() != parent:  # it died before that: nobody is left to answer
        os._exit(0)


def _child_main(
    connection: Connection,
    parent: int,
    niceness: int,
    threads: int,
    planning_threads: int | None,
    inline: bool,
    log_level: int,
    compilation_cache: str | None,
) -> None:
    """The computing process: take `niceness` before JAX starts a thread, then answer calls."""
    # Ctrl-C in a terminal reaches the whole process group: the server decides when this one ends.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent(parent)
    if hasattr(os, "setpriority"):
        try:  # absolute: a process restarted from a lowered thread starts at that thread's niceness
            os.setpriority(os.PRIO_PROCESS, 0, niceness)
        except PermissionError:  # below the niceness it was started with: only root may
            log.warning("the computing process keeps niceness %d", os.getpriority(os.PRIO_PROCESS, 0))
    logging.basicConfig(
        level=log_level, stream=sys.stderr, format="%(asctime)s ard compute %(levelname)s %(name)s: %(message)s"
    )
    from ard_pp_service.app import run_computations_inline
    from ard_pp_service.errors import Cancelled

    run_computations_inline(inline)  # as the server: two sessions' computations never queue
    if compilation_cache:  # the server's cache: what either compiled, the other loads
        from ard_pp.compilation_cache import enable_compilation_cache

        enable_compilation_cache(compilation_cache)
    import jax

    from ard_pp.executors import LocalExecutor

    jax.numpy.zeros(1).block_until_ready()  # JAX's client and its threads, before the first call
    from ard_pp_service.worlds import WorldCatalog

    worlds = WorldCatalog()  # installed worlds, kept warm between calls as the server keeps its own
    executor = LocalExecutor(planning_threads)
    pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="ard-compute")
    send_lock = threading.Lock()
    cancels: dict[int, threading.Event] = {}

    def send(message: tuple[Any, ...]) -> None:
        with send_lock:
            connection.send_bytes(pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL))

    def run(call_id: int, kind: str, args: tuple[Any, ...], cancel: threading.Event) -> None:
        def progress(done: int, total: int) -> None:
            if cancel.is_set():
                raise Cancelled("the client cancelled the proposal")
            send(("progress", call_id, done, total))

        try:
            result = _CALLS[kind](worlds, executor, *args, progress)
            message: tuple[Any, ...] = ("result", call_id, pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL))
        except Exception as error:  # every failure goes back to the server's caller, with where it was
            error.add_note("in the computing process:\n" + traceback.format_exc())
            message = ("error", call_id, _dumped_error(error))
        finally:
            cancels.pop(call_id, None)
        try:
            send(message)
        except OSError:  # the server has gone
            os._exit(0)

    try:
        send(("ready",))
        while True:
            try:
                message = pickle.loads(connection.recv_bytes())
            except (EOFError, OSError):  # the server closed its end or died: nothing is left to answer
                os._exit(0)
            if message[0] == "call":
                _, call_id, kind, args, cancelled = message
                cancels[call_id] = cancel = threading.Event()
                if cancelled:  # cancelled before it was sent: it stops at its first report
                    cancel.set()
                pool.submit(run, call_id, kind, args, cancel)
            elif message[0] == "cancel":
                event = cancels.get(message[1])
                if event is not None:
                    event.set()
            elif message[0] == "exit":  # the server stops: calls in flight end with the process
                os._exit(0)
    except BaseException:  # never linger half alive: the server restarts a process that ended
        log.exception("the computing process failed")
        os._exit(1)


# --- in the server ------------------------------------------------------------------------------


class _Pending:
    def __init__(self, on_progress: Callable[[int, int], None] | None, cancel: threading.Event | None) -> None:
        self.future: Future[Any] = Future()
        self.on_progress = on_progress
        self.cancel = cancel
        self.cancel_sent = False


@dataclass(frozen=True)
class _Settings:
    """How a computing process is started (the same for each restart)."""

    niceness: int  # absolute: the server's own plus --compute-nice, capped at 19
    threads: int
    planning_threads: int | None
    inline: bool
    compilation_cache: str | None


class _Child:
    """One started computing process: its pipe, its reader thread and its calls in flight."""

    def __init__(self, settings: _Settings) -> None:
        context = multiprocessing.get_context("spawn")
        self.connection, child_end = context.Pipe(duplex=True)
        self.process = context.Process(
            target=_child_main,
            args=(
                child_end,
                os.getpid(),
                settings.niceness,
                settings.threads,
                settings.planning_threads,
                settings.inline,
                logging.getLogger().getEffectiveLevel(),
                settings.compilation_cache,
            ),
            name="ard-compute",
            daemon=True,
        )
        try:
            self.process.start()
        finally:
            child_end.close()
        self.ready = threading.Event()
        self.dead = False
        self.pending: dict[int, _Pending] = {}
        self.lock = threading.Lock()  # the flags below: never held across the pipe's I/O
        self.write_lock = threading.Lock()  # one message at a time into the pipe
        self.stopped = False  # held with SIGSTOP (ard_pp_service.interactive_first)
        self.closing = False
        threading.Thread(target=self._read, name="ard-compute-reader", daemon=True).start()

    def stop(self) -> bool:
        """SIGSTOP the process if it is computing anything; whether it was stopped."""
        with self.lock:
            if self.dead or self.closing or self.stopped or not self.pending or self.process.pid is None:
                return False
            try:
                os.kill(self.process.pid, signal.SIGSTOP)
            except ProcessLookupError:
                return False
            self.stopped = True
            return True

    def resume(self) -> None:
        """SIGCONT the process if `stop` stopped it."""
        with self.lock:
            if not self.stopped:
                return
            self.stopped = False
            try:
                os.kill(self.process.pid, signal.SIGCONT)  # type: ignore[arg-type]  # stopped: it has one
            except ProcessLookupError:
                pass

    def _read(self) -> None:
        try:
            while True:
                try:
                    message = pickle.loads(self.connection.recv_bytes())
                except (EOFError, OSError):
                    break
                self._take(message)
        except Exception:  # a bug here must not leave callers waiting: they fail below
            log.exception("the computing process's reader failed")
        finally:
            with self.lock:
                self.dead = True
                orphans, self.pending = list(self.pending.values()), {}
            self.ready.set()  # wake a caller waiting for a start that will never come
            for pending in orphans:
                pending.future.set_exception(ComputeProcessDied("the computing process ended during the call"))

    def _take(self, message: tuple[Any, ...]) -> None:
        """One message of the process: ready, a call's progress, or its outcome."""
        kind = message[0]
        if kind == "ready":
            self.ready.set()
            return
        pending = self.pending.get(message[1])
        if pending is None:
            return
        if kind == "progress":
            if pending.on_progress is not None:
                try:
                    pending.on_progress(message[2], message[3])
                except Exception:  # a listener's failure must not stop the reader
                    log.exception("a progress listener failed")
            self.cancel_if_asked(message[1], pending)  # before the next report, not at the next poll
            return
        self.pending.pop(message[1], None)
        try:
            value = pickle.loads(message[2])
        except Exception as error:  # a result class this side cannot load
            pending.future.set_exception(RemoteError(f"the computing process's answer did not load: {error!r}"))
            return
        if kind == "result":
            pending.future.set_result(value)
        else:
            pending.future.set_exception(value)

    def cancel_if_asked(self, call_id: int, pending: _Pending) -> None:
        """Tell the process to stop call `call_id` once its caller cancelled it (once)."""
        if pending.cancel is not None and pending.cancel.is_set() and not pending.cancel_sent:
            pending.cancel_sent = True
            try:
                self.send(("cancel", call_id))
            except (ComputeProcessDied, OSError):
                pass  # the reader fails the call

    def send(self, message: tuple[Any, ...]) -> None:
        # The flags' lock is not held while writing: into a process held stopped a large snapshot
        # blocks until it is let go, and letting it go (resume) takes that lock.
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        with self.lock:
            if self.dead:
                raise ComputeProcessDied("the computing process has ended")
        with self.write_lock:
            self.connection.send_bytes(data)

    def close(self) -> None:
        with self.lock:
            self.closing = True
        self.resume()  # a stopped process reads nothing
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
        if not self.process.is_alive():
            self.process.close()


class ComputeProcess:
    """The server's computing process (started at once, restarted when it dies).

    Args:
      nice: how much lower than the creating thread (the server's main thread) every thread of the
        process runs (0-19; Linux and macOS).
      threads: calls computed at once (different sessions); the server's `--workers`.
      planning_threads: the threads each call plans on (`LocalExecutor(num_threads)`; None: one
        per core); the server's `--executor-workers`.
      inline: JAX runs each computation on the thread that asks (as `ard serve` does by default).
      compilation_cache: JAX's persistent cache folder, shared with the server (None: none).
      hold_for_interactive: hold the process stopped while interactive calls run
        (`interactive()`; `ard_pp_service.interactive_first`); False: it always runs.
    """

    def __init__(
        self,
        nice: int,
        threads: int = 2,
        planning_threads: int | None = None,
        inline: bool = True,
        compilation_cache: str | None = None,
        hold_for_interactive: bool = True,
    ) -> None:
        own = os.getpriority(os.PRIO_PROCESS, 0) if hasattr(os, "getpriority") else 0
        self._settings = _Settings(min(19, own + max(0, nice)), threads, planning_threads, inline, compilation_cache)
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._restarts = True
        self._child = _Child(self._settings)
        self._stopped: _Child | None = None
        self._hold = Hold(self._stop, self._resume) if hold_for_interactive else None

    @property
    def hold(self) -> Hold | None:
        """The policy holding the process while interactive calls run (None: never held)."""
        return self._hold

    def interactive(self) -> AbstractContextManager[None]:
        """A context for an interactive call: the process is held stopped meanwhile (and briefly after)."""
        return self._hold.interactive() if self._hold is not None else nullcontext()

    def _stop(self) -> bool:
        child = self._child
        if child.stop():
            self._stopped = child
            return True
        return False

    def _resume(self) -> None:
        child, self._stopped = self._stopped, None
        if child is not None:
            child.resume()

    @property
    def pid(self) -> int | None:
        """The computing process's id (None before it started)."""
        return self._child.process.pid

    def _current(self) -> _Child:
        """The live child, restarted when the last one died (unless the server is stopping)."""
        with self._lock:
            if self._child.dead or not self._child.process.is_alive():
                if not self._restarts:
                    raise ComputeProcessDied("the server is shutting down")
                code = self._child.process.exitcode
                log.warning("the computing process ended (exit code %s); starting a new one", code)
                self._child.close()
                self._child = _Child(self._settings)
            return self._child

    def stop_restarting(self) -> None:
        """From now on a process that ends stays ended (the server is stopping: calls in flight
        finish on the live one)."""
        with self._lock:
            self._restarts = False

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
        cancelled = cancel is not None and cancel.is_set()  # already: it stops at its first report there
        pending.cancel_sent = cancelled
        try:
            child.send(("call", call_id, kind, args, cancelled))
        except (ComputeProcessDied, OSError) as error:
            child.pending.pop(call_id, None)
            raise ComputeProcessDied(str(error)) from error
        while True:
            try:
                return pending.future.result(timeout=CANCEL_POLL_S)
            except concurrent.futures.TimeoutError:
                child.cancel_if_asked(call_id, pending)

    def close(self) -> None:
        """End the process (the calls in flight fail with ComputeProcessDied)."""
        if self._hold is not None:
            self._hold.close()  # lets it go, and never holds it again
            log.info("the computing process was held %d times, %.1f s in all", self._hold.holds, self._hold.held_s)
        with self._lock:
            self._restarts = False
            self._child.close()
