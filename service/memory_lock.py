"""Keeping a server's pages in RAM (`ard serve --lock-memory`, `ard studio --lock-memory`).

Some hosts take memory back from a process that is not using it (memory pressure with swap, or a
kernel that reclaims cold pages on its own, such as a DAMON pageout scheme without filters): the
code a slider's request runs, cold between two moves, is then read back from disk on the next one.
The lock keeps it resident. It was added against 50-150 ms stalls on this project's benchmark VMs
that were first put down to their DAMON scheme; that scheme turned out to reclaim only page cache
no process maps, and the stalls found since were a world's candidate set made on the service's
event loop (docs/studio.md). What the lock buys there is within the spread of the runs so far.

`mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)` keeps every page the process has touched, and
will touch, resident (ONFAULT: memory reserved but never touched is not committed). Locked memory
counts against RLIMIT_MEMLOCK unless the process holds CAP_IPC_LOCK, and allocations beyond that
limit would fail later, so the lock is only taken where the limit cannot be reached: with
CAP_IPC_LOCK or an unlimited `ulimit -l`.
"""

from __future__ import annotations

import argparse
import ctypes
import logging
import os
import resource
import sys

log = logging.getLogger(__name__)

MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4
CAP_IPC_LOCK = 14  # its bit in /proc/self/status's CapEff


def add_lock_memory_flag(parser: argparse.ArgumentParser, whose: str) -> None:
    """`--lock-memory` / `--no-lock-memory` on `parser` (default: off, or ARD_LOCK_MEMORY=1); `whose`
    names the pages in its help ("the server's")."""
    parser.add_argument(
        "--lock-memory",
        action=argparse.BooleanOptionalAction,
        default=os.environ.get("ARD_LOCK_MEMORY", "") == "1",
        help=f"keep {whose} pages in RAM (mlockall), where the host pages out idle memory on its own; "
        "needs CAP_IPC_LOCK or an unlimited `ulimit -l`, else a warning (or ARD_LOCK_MEMORY=1)",
    )


def may_lock_all() -> str | None:
    """None where locking every page is safe here, else why not (one sentence)."""
    if not sys.platform.startswith("linux"):
        return "locking memory is supported on Linux only"
    soft, _hard = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if soft == resource.RLIM_INFINITY:
        return None
    with open("/proc/self/status") as status:
        effective = next((line.split()[1] for line in status if line.startswith("CapEff:")), "0")
    if int(effective, 16) >> CAP_IPC_LOCK & 1:
        return None
    return (
        f"the lock needs CAP_IPC_LOCK or an unlimited `ulimit -l` (it is {soft // 1024} KiB): "
        "a server outgrows that limit and its allocations would then fail"
    )


def lock_memory(what: str) -> bool:
    """Lock the process's pages in RAM (see the module); True when locked. Where it cannot be, the
    reason is logged as a warning and the process goes on unlocked."""
    refusal = may_lock_all()
    if refusal is None:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT) == 0:
            log.info("%s: memory locked in RAM (--lock-memory)", what)
            return True
        refusal = f"mlockall failed: {os.strerror(ctypes.get_errno())}"
    log.warning("%s: --lock-memory not applied: %s", what, refusal)
    return False
