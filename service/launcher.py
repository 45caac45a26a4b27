"""Start `ard serve` as a subprocess and wait until it listens: for tests, benchmarks and scripts."""

from __future__ import annotations

import collections
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

# A session small enough that tests and service benchmarks measure the service, not the inference.
SMALL_SESSION = {
    "num_normalisers": 60,
    "num_particles": 400,
    "rejuvenation_steps": 2,
    "num_candidates": 4,
    "num_proposal_particles": 8,
    "seed": 7,
}


@dataclass
class RunningServer:
    process: subprocess.Popen[str]
    address: str
    db: str
    args: list[str]
    output: collections.deque[str] = field(default_factory=lambda: collections.deque(maxlen=5000))

    def log(self) -> str:
        """What the process printed so far (its last 5,000 lines)."""
        return "".join(self.output)

    def kill(self) -> None:
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(timeout=30)

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.kill()


def start_process(
    args: list[str], cwd: str | None = None, what: str = "server", env: Mapping[str, str] | None = None
) -> tuple[subprocess.Popen[str], str, collections.deque[str]]:
    """Start a process that prints a 'serving on HOST:PORT' line; returns it, "127.0.0.1:PORT" and
    the deque its output keeps going to. `env`: the process's whole environment (default: ours)."""
    environment = None if env is None else dict(env)
    process = subprocess.Popen(
        args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd, env=environment
    )
    stdout = process.stdout
    assert stdout is not None  # stdout=PIPE
    deadline = time.time() + 120
    lines: collections.deque[str] = collections.deque(maxlen=5000)
    while time.time() < deadline:
        line = stdout.readline()
        if not line and process.poll() is not None:
            raise RuntimeError(f"{what} exited with {process.returncode}: {''.join(list(lines)[-20:])}")
        lines.append(line)
        match = re.search(r"serving on ([\w.\[\]:-]+):(\d+)", line)
        if match:
            # Keep draining the output so the server never blocks on a full pipe.
            threading.Thread(target=lambda: lines.extend(stdout), daemon=True).start()
            return process, f"127.0.0.1:{match.group(2)}", lines
    process.kill()
    raise RuntimeError(f"{what} did not start within 120 s")


def start_server(
    db: str, *extra: str, port: int = 0, cwd: str | None = None, env: Mapping[str, str] | None = None
) -> RunningServer:
    """Start `ard serve` and wait for its 'serving on' line (which names the bound port)."""
    args = [sys.executable, "-m", "ard_pp.cli", "serve", "--port", str(port), "--db", db, *extra]
    process, address, output = start_process(args, cwd, "ard serve", env)
    return RunningServer(process, address, db, args, output)


def start_world_server(world: str = "lavaland", *extra: str, port: int = 0, cwd: str | None = None) -> RunningServer:
    """Start `ard world serve --world WORLD` (a Python world as a WorldService) and wait until it listens."""
    args = [sys.executable, "-m", "ard_pp.cli", "world", "serve", "--world", world, "--port", str(port), *extra]
    process, address, output = start_process(args, cwd, "ard world serve")
    return RunningServer(process, address, "", args, output)
