"""A real studio (`ard studio`) over a real service (`ard serve`) on free ports, and a small JSON
client of its HTTP API: for the browser tests, the studio benchmark and the screenshot script.

The studio runs in a process group of its own, so `kill()` ends it and the service it started
(SIGKILL to the group: nothing gets to flush or close).
"""

from __future__ import annotations

import collections
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

START_SECONDS = 300.0  # the service compiles its warm-up worlds before it serves
_ADDRESS = re.compile(r"(https?://[\w.\[\]:-]+)/?\S*#token=([\w.~%-]+)")


class ApiError(Exception):
    """A refused studio request: its status and `{"error": ...}` body."""

    def __init__(self, status: int, body: Any) -> None:
        super().__init__(f"{status}: {body}")
        self.status = status
        self.body = body


@dataclass
class Studio:
    """A running `ard studio`: its address, admin token, home folder and output."""

    process: subprocess.Popen[str]
    base_url: str
    admin_token: str
    home: str
    args: list[str]
    output: collections.deque[str] = field(default_factory=lambda: collections.deque(maxlen=5000))

    def log(self) -> str:
        return "".join(self.output)

    def url(self, token: str | None = None, path: str = "/") -> str:
        """The page's address with `token` (default: the admin's) in the fragment."""
        return f"{self.base_url}{path}#token={token or self.admin_token}"

    def api(self, method: str, path: str, body: Any = None, token: str | None = None, timeout: float = 120) -> Any:
        """One JSON request to the studio's API; raises ApiError when refused."""
        return request(self.base_url, method, path, body, token or self.admin_token, timeout)

    def events(
        self, path: str, body: Any = None, token: str | None = None, timeout: float = 300
    ) -> Iterator[tuple[str, Any]]:
        """POST `path` and yield its server-sent events as (event, data) pairs."""
        return stream_events(self.base_url, path, body, token or self.admin_token, timeout)

    def kill(self) -> None:
        """SIGKILL the studio and everything it started (its service)."""
        try:
            os.killpg(self.process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.process.wait(timeout=30)

    def stop(self) -> None:
        """SIGTERM the studio's process group; SIGKILL what is left after 30 s."""
        if self.process.poll() is None:
            try:
                os.killpg(self.process.pid, signal.SIGTERM)
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.kill()
            except ProcessLookupError:
                pass
        try:  # the service it started, should it outlive the studio
            os.killpg(self.process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def start_studio(
    home: str,
    *extra: str,
    port: int = 0,
    env: Mapping[str, str] | None = None,
    start_seconds: float = START_SECONDS,
) -> Studio:
    """Start `ard studio --port PORT` with ARD_STUDIO_HOME=`home` (its database and, without
    `--service` in `extra`, its own service's sessions) and wait until it prints its address."""
    args = [sys.executable, "-m", "ard_pp.cli", "studio", "--port", str(port), *extra]
    environment = {**(os.environ if env is None else env), "ARD_STUDIO_HOME": home}
    process = subprocess.Popen(
        args,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=environment,
        start_new_session=True,  # its own process group: kill() reaches its service too
    )
    stdout = process.stdout
    assert stdout is not None  # stdout=PIPE
    lines: collections.deque[str] = collections.deque(maxlen=5000)
    found: list[tuple[str, str]] = []

    def drain() -> None:  # keep reading so the studio never blocks on a full pipe
        for line in stdout:
            lines.append(line)
            match = _ADDRESS.search(line)
            if match and not found:
                found.append((match.group(1), match.group(2)))

    threading.Thread(target=drain, daemon=True).start()
    deadline = time.monotonic() + start_seconds
    while time.monotonic() < deadline:
        if found and _healthy(found[0][0], found[0][1]):
            return Studio(process, found[0][0], found[0][1], home, args, lines)
        if process.poll() is not None:
            time.sleep(0.2)  # the rest of its output
            raise RuntimeError(f"ard studio exited with {process.returncode}: {''.join(list(lines)[-30:])}")
        time.sleep(0.1)
    studio = Studio(process, "", "", home, args, lines)
    studio.kill()
    raise RuntimeError(f"ard studio did not serve within {start_seconds:.0f} s: {''.join(list(lines)[-30:])}")


def _healthy(base_url: str, token: str) -> bool:
    # Serving means the studio answers and its service is ready (it lists the worlds).
    try:
        request(base_url, "GET", "/api/worlds", None, token, 10)
    except (ApiError, OSError):
        return False
    return True


def request(base_url: str, method: str, path: str, body: Any, token: str, timeout: float = 120) -> Any:
    """One JSON request; the answer's JSON (None when empty); raises ApiError when refused."""
    data = None if body is None else json.dumps(body).encode()
    headers = {"Authorization": f"Bearer {token}", "Accept": "application/json"}
    if data is not None or method != "GET":
        headers["Content-Type"] = "application/json"
        data = data if data is not None else b"{}"
    req = urllib.request.Request(base_url + path, data=data, method=method, headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as answer:
            text = answer.read()
    except urllib.error.HTTPError as error:
        raw = error.read()
        try:
            parsed: Any = json.loads(raw)
        except ValueError:
            parsed = raw.decode(errors="replace")
        raise ApiError(error.code, parsed) from None
    return json.loads(text) if text else None


def stream_events(base_url: str, path: str, body: Any, token: str, timeout: float = 300) -> Iterator[tuple[str, Any]]:
    """POST `path` with a JSON body and yield its text/event-stream events as (event, data)."""
    headers = {"Authorization": f"Bearer {token}", "Content-Type": "application/json", "Accept": "text/event-stream"}
    data = json.dumps({} if body is None else body).encode()
    req = urllib.request.Request(base_url + path, data=data, method="POST", headers=headers)
    try:
        answer = urllib.request.urlopen(req, timeout=timeout)
    except urllib.error.HTTPError as error:
        raise ApiError(error.code, error.read().decode(errors="replace")) from None
    with answer:
        event, payload = "message", list[str]()
        for raw in answer:
            line = raw.decode().rstrip("\r\n")
            if not line:
                if payload:
                    yield event, json.loads("\n".join(payload))
                event, payload = "message", []
            elif line.startswith("event:"):
                event = line[6:].strip()
            elif line.startswith("data:"):
                payload.append(line[5:].strip())


def propose(studio: Studio, design_id: str, acquisition: str = "max_info", token: str | None = None) -> Any:
    """Ask for a design's next proposal through the API; the Proposal (raises ApiError on an error event)."""
    for event, data in studio.events(f"/api/designs/{design_id}/proposals", {"acquisition": acquisition}, token):
        if event == "proposal":
            return data
        if event == "error":
            raise ApiError(500, data)
    raise ApiError(500, "the proposal stream ended without a proposal")


def percentiles(values_ms: Sequence[float]) -> dict[str, float | int]:
    """p50/p95/max (ms) and the count of `values_ms`."""
    ordered = sorted(values_ms)
    if not ordered:
        return {"n": 0}

    def at(q: float) -> float:
        # Linear interpolation between order statistics (numpy's default).
        position = q * (len(ordered) - 1)
        low = int(position)
        high = min(low + 1, len(ordered) - 1)
        return ordered[low] + (ordered[high] - ordered[low]) * (position - low)

    return {
        "p50_ms": round(at(0.5), 2),
        "p95_ms": round(at(0.95), 2),
        "max_ms": round(ordered[-1], 2),
        "n": len(ordered),
    }
