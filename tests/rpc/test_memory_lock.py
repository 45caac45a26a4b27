"""`--lock-memory`: a real `ard serve` and `ard studio` (with its own service) keep their pages in RAM
where the process may lock them all, and say why not, going on unlocked, where it may not."""

import os
import subprocess
import sys

import pytest

from ard_pp_service.memory_lock import may_lock_all
from tests.studio.studio_stack import start_studio

from .server_helpers import start_server


def locked_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmLck:"))


def test_the_server_and_the_studio_lock_their_memory_or_say_why_not(tmp_path):
    allowed = may_lock_all() is None
    server = start_server(str(tmp_path / "ard.sqlite"), "--warm-up", "none", "--lock-memory")
    studio = start_studio(str(tmp_path / "studio"), "--lock-memory")
    try:
        children = subprocess.run(["pgrep", "-P", str(studio.process.pid)], capture_output=True, text=True).stdout
        own_service = next(int(p) for p in children.split() if b"serve" in open(f"/proc/{p}/cmdline", "rb").read())
        processes = (server.process.pid, server.log()), (studio.process.pid, studio.log()), (own_service, studio.log())
        for pid, log in processes:
            if allowed:
                assert locked_kib(pid) > 10_000  # the interpreter and its libraries at least
            else:
                assert locked_kib(pid) == 0 and "--lock-memory not applied" in log
    finally:
        studio.stop()
        server.stop()


def test_without_the_flag_nothing_is_locked(server):
    assert locked_kib(server.process.pid) == 0


def test_a_limit_the_server_would_outgrow_is_refused_without_the_capability():
    # A child with a small RLIMIT_MEMLOCK and no CAP_IPC_LOCK (dropped by setpriv where it exists).
    code = "from ard_pp_service.memory_lock import may_lock_all; print(may_lock_all())"
    limit = "import resource; resource.setrlimit(resource.RLIMIT_MEMLOCK, (8 << 20, 8 << 20)); "
    command = [sys.executable, "-c", limit + code]
    if os.geteuid() == 0:
        if subprocess.run(["which", "setpriv"], capture_output=True).returncode != 0:
            pytest.skip("root holds CAP_IPC_LOCK, and setpriv (util-linux) is not here to drop it")
        command = ["setpriv", "--inh-caps=-all", "--bounding-set=-ipc_lock", *command]
    out = subprocess.run(command, capture_output=True, text=True, check=True).stdout
    assert "CAP_IPC_LOCK" in out and "8192 KiB" in out
