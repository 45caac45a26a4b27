"""Interactive calls first: the computing process is held stopped while a slider's plan is served.

Why stop it rather than lower it further: the computing process already runs at nice 10 (nice 19
and SCHED_IDLE measured no better), yet with two participants answering and proposing back to
back the sliders' p95 doubled on a 2-core machine. What is left is not CPU time but what a priority
cannot share out: the memory bandwidth and caches that a proposal's batched plans stream through,
and on a VM the sibling hyperthread. Only not running at the same moment separates them. So while
an interactive call is in flight, and for a short grace after it (the reply still has to reach the
page and be drawn), the process is sent SIGSTOP, and SIGCONT after.

The background work is never starved: the process is held at most `max_hold_s` at a stretch, and
after being let go it runs at least `min_run_s` before it can be held again; so under sliders that
never rest it still gets `min_run_s / (min_run_s + max_hold_s)` of the time (a fifth by default),
and a proposal that takes 50 ms alone takes at most five times as long. With nobody at a slider it
runs as before. Holding a process that computes nothing is skipped.

`Hold` only decides when; what stopping and letting go mean comes from its caller
(`ard_pp_service.compute_process.ComputeProcess.stop` and `.resume`), so the policy is tested on
its own with a fake clock.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

log = logging.getLogger(__name__)

# Defaults, measured with benchmarks/bench_studio.py (docs/studio.md).
GRACE_S = 0.015  # after an interactive call ends: its reply is relayed and drawn meanwhile
MAX_HOLD_S = 0.2  # the longest the background work is held at a stretch
MIN_RUN_S = 0.05  # the shortest it then runs before it may be held again


class Hold:
    """Holds background work (through `stop`/`resume`) while interactive calls run.

    Args:
      stop: stop the background work; returns False where there was nothing to stop (it was idle).
      resume: let it go on. Called once for every `stop` that returned True.
      grace_s, max_hold_s, min_run_s: the policy above (seconds).
      clock: monotonic seconds (a fake one in tests).
      timer: when False no thread is started and `tick` must be called (tests); otherwise a daemon
        thread lets the work go when its grace or its longest hold ends.
    """

    def __init__(
        self,
        stop: Callable[[], bool],
        resume: Callable[[], None],
        grace_s: float = GRACE_S,
        max_hold_s: float = MAX_HOLD_S,
        min_run_s: float = MIN_RUN_S,
        clock: Callable[[], float] = time.monotonic,
        timer: bool = True,
    ) -> None:
        if grace_s < 0 or max_hold_s <= 0 or min_run_s <= 0:
            raise ValueError(
                f"Hold needs grace_s >= 0 and positive max_hold_s, min_run_s; got {grace_s, max_hold_s, min_run_s}"
            )
        self._stop, self._resume = stop, resume
        self.grace_s, self.max_hold_s, self.min_run_s = grace_s, max_hold_s, min_run_s
        self._clock = clock
        self._changed = threading.Condition()
        self._active = 0  # interactive calls in flight
        self._grace_until = -math.inf
        self._held_since: float | None = None  # None: running
        self._released_at = -math.inf
        self._closed = False
        self.held_s = 0.0  # total time held (for the benchmark and the logs)
        self.holds = 0
        if timer:
            threading.Thread(target=self._watch, name="ard-interactive-first", daemon=True).start()

    @contextmanager
    def interactive(self) -> Iterator[None]:
        """The block is an interactive call: background work is held meanwhile (and for the grace)."""
        self.enter()
        try:
            yield
        finally:
            self.leave()

    def enter(self) -> None:
        with self._changed:
            self._active += 1
            self._settle(self._clock())  # at once, on the caller's thread: not after a thread switch
            self._changed.notify()  # (its callbacks never raise: see _call)

    def leave(self) -> None:
        with self._changed:
            self._active -= 1
            if self._active == 0:
                self._grace_until = self._clock() + self.grace_s
            self._changed.notify()

    @property
    def holding(self) -> bool:
        with self._changed:
            return self._held_since is not None

    def tick(self) -> float | None:
        """Apply the policy now; returns when it should be applied next (clock seconds; None: on the
        next enter or leave)."""
        with self._changed:
            return self._settle(self._clock())

    def close(self) -> None:
        """Let the work go for good (the server stops, or the process is replaced)."""
        with self._changed:
            self._closed = True
            if self._held_since is not None:
                self._let_go(self._clock())
            self._changed.notify()

    def _wanted(self, now: float) -> bool:
        return not self._closed and (self._active > 0 or now < self._grace_until)

    def _let_go(self, now: float) -> None:
        assert self._held_since is not None
        self.held_s += now - self._held_since
        self._held_since = None
        self._released_at = now
        _call(self._resume, "letting the background work go")

    def _try_stop(self) -> bool:
        stopped = _call(self._stop, "holding the background work")
        return bool(stopped)

    def _settle(self, now: float) -> float | None:
        """Hold or let go as the policy says at `now`; the next time anything may change."""
        wanted = self._wanted(now)
        if self._held_since is not None:
            hold_ends = self._held_since + self.max_hold_s
            if not wanted or now >= hold_ends:
                self._let_go(now)
            else:
                return hold_ends if self._active else min(hold_ends, self._grace_until)
        if not wanted:
            return None
        may_hold_at = self._released_at + self.min_run_s
        if now < may_hold_at:
            return may_hold_at
        if self._try_stop():
            self._held_since = now
            self.holds += 1
            return now + (self.max_hold_s if self._active else min(self.max_hold_s, self._grace_until - now))
        return None  # nothing to hold: looked at again on the next interactive call

    def _watch(self) -> None:
        with self._changed:
            while not self._closed:
                try:
                    wake = self._settle(self._clock())
                except Exception:  # a bug here must not leave the work held with nobody to let it go
                    log.exception("the interactive-first policy failed; looking again in %.2f s", self.max_hold_s)
                    wake = self._clock() + self.max_hold_s
                timeout = None if wake is None else max(0.0, wake - self._clock())
                self._changed.wait(timeout)


def _call(callback: Callable[[], object], doing: str) -> object:
    """`callback()`, its failure logged rather than raised (False then): the policy's state must stay
    what it says whatever the process does."""
    try:
        return callback()
    except Exception:
        log.exception("%s failed", doing)
        return False
