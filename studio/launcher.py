"""Running the studio: its own `ard serve` when no service is given, then uvicorn on a bound socket.

The studio's address is written to stdout once it accepts connections, twice: a line for tools
("ard studio serving on HOST:PORT", the form ard_pp_service.launcher.start_process waits for) and
the link to open, with the admin token in the fragment (never sent to a server, kept by the page).
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
import os
import secrets
import signal
import socket
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported where used: `ard studio --help` needs neither grpc nor uvicorn
    from ard_pp_studio.context import StudioSettings

logger = logging.getLogger(__name__)

SERVICE_DB = "ard.sqlite"
SERVICE_TOKEN_FILE = "service-token"
HEALTH_TIMEOUT_S = 600.0


@dataclass(frozen=True)
class StudioOptions:
    """`ard studio`'s options (cli.parse_options)."""

    host: str = "127.0.0.1"
    port: int = 8765
    service: str | None = None  # "HOST:PORT" of a running `ard serve`; None: start one
    home: Path = Path("~/.local/share/ard-pp/studio").expanduser()
    admin_token: str | None = None  # None: a fresh one
    service_token: str | None = None
    warm_up: tuple[str, ...] = ()  # worlds the studio's own service compiles at start
    lock_memory: bool = False  # keep the studio's pages (and its own service's) in RAM


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on host:port (0: a free port), so the port is known before serving."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    listener = socket.create_server((host, port), family=family, backlog=128)
    # The same socket, saying it is TCP (create_server leaves its protocol 0): asyncio turns Nagle's
    # algorithm off (TCP_NODELAY) only on accepted connections whose socket says so, and with it on
    # an answer's body, written after its headers, waits for the browser's delayed ACK (~40 ms).
    return socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP, fileno=listener.detach())


def url_of(host: str, port: int) -> str:
    shown = "127.0.0.1" if host in ("0.0.0.0", "") else f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/"


def own_service_token(home: Path) -> str:
    """The token of the studio's own service, made once and kept in HOME/service-token (mode 0600): the
    service owns each session by its token's digest, so a fresh token per start would hide every
    session (every participant's design) after a restart."""
    path = home / SERVICE_TOKEN_FILE
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        kept = path.read_text().strip()
        if kept:
            return kept
        fd = os.open(path, os.O_WRONLY | os.O_TRUNC)  # left empty by a crash while it was made
    with os.fdopen(fd, "w") as file:
        token = secrets.token_urlsafe(24)
        file.write(token + "\n")
    return token


class OwnService:
    """An `ard serve` of the studio's own over HOME/ard.sqlite on a free loopback port, with its token
    (own_service_token) passed in its environment (not on its command line, where `ps` would show it)."""

    def __init__(self, home: Path, warm_up: tuple[str, ...], lock_memory: bool = False) -> None:
        from ard_pp_service.launcher import start_process

        self.token = own_service_token(home)
        args = [sys.executable, "-m", "ard_pp.cli", "serve", "--host", "127.0.0.1", "--port", "0"]
        args += ["--db", str(home / SERVICE_DB)]
        for world in warm_up or ("none",):
            args += ["--warm-up", world]
        if lock_memory:
            args.append("--lock-memory")
        logger.info("starting the studio's own service over %s", home / SERVICE_DB)
        self.process, self.address, self.output = start_process(
            args, what="ard serve", env={**os.environ, "ARD_TOKEN": self.token}
        )
        logger.info("the service listens on %s", self.address)

    def stop(self) -> None:
        if self.process.poll() is None:
            logger.info("stopping the studio's service")
            self.process.terminate()
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=30)

    def log_tail(self, lines: int = 20) -> str:
        return "".join(list(self.output)[-lines:])


def wait_for_service(address: str, token: str | None, timeout: float = HEALTH_TIMEOUT_S) -> None:
    """Block until the service reports SERVING (it compiles its warm-up worlds first)."""
    from ard_pp_service.client import ArdClient

    logger.info("waiting for the service at %s to be healthy", address)
    with ArdClient(address, token) as client:
        if not client.wait_until_healthy(timeout=timeout):
            raise RuntimeError(f"the service at {address} was not healthy within {timeout:.0f} s")
    logger.info("the service at %s is healthy", address)


async def serve(settings: StudioSettings, listener: socket.socket, url: str) -> None:
    """Serve the studio on `listener` until interrupted (SIGINT, SIGTERM)."""
    import uvicorn

    from ard_pp_studio.app import create_app

    config = uvicorn.Config(create_app(settings), log_config=None, access_log=False, timeout_graceful_shutdown=5)
    server = uvicorn.Server(config)
    task = asyncio.create_task(server.serve(sockets=[listener]))
    while not server.started and not task.done():
        await asyncio.sleep(0.05)
    if server.started:
        from ard_pp_service.heap import freeze_startup_heap

        freeze_startup_heap("studio started")
        host, port = listener.getsockname()[:2]
        sys.stdout.write(f"ard studio serving on {host}:{port}\n")
        sys.stdout.write(f"open {url}#token={settings.admin_token}\n")
        sys.stdout.flush()
    await task


class Stopped(Exception):
    """SIGTERM reached the studio: it stops, and its own service with it."""


def _raise_stopped(signum: int, frame: object) -> None:
    raise Stopped


def run(options: StudioOptions) -> int:
    """Run the studio (and its own service, stopped on the way out); the exit status.

    SIGINT and SIGTERM stop it gracefully (uvicorn finishes its requests, then re-raises the signal
    it caught: SIGTERM then raises Stopped here rather than ending the process on the spot, so the
    own service is stopped too).
    """
    options.home.mkdir(parents=True, exist_ok=True)
    if options.lock_memory:
        from ard_pp_service.memory_lock import lock_memory

        lock_memory("ard studio")
    listener = bind(options.host, options.port)
    port = listener.getsockname()[1]
    own: OwnService | None = None
    previous = signal.signal(signal.SIGTERM, _raise_stopped)
    try:
        token: str | None
        if options.service is None:
            own = OwnService(options.home, options.warm_up, options.lock_memory)
            address, token = own.address, own.token
        else:
            address, token = options.service, options.service_token
        wait_for_service(address, token)
        from ard_pp_studio.context import StudioSettings

        settings = StudioSettings(
            service=address,
            home=options.home,
            admin_token=options.admin_token or secrets.token_urlsafe(24),
            service_token=token,
        )
        asyncio.run(serve(settings, listener, url_of(options.host, port)))
    except (Stopped, KeyboardInterrupt):
        logger.info("the studio stops")
    except RuntimeError as error:
        logger.error("%s", error)
        if own is not None:
            logger.error("the service's last lines:\n%s", own.log_tail())
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
        listener.close()
        if own is not None:
            own.stop()
    return 0
