"""What an operator and a session say about remote worlds: endpoint names and the call policy.

Light on purpose (no grpc, no JAX): `ard serve` checks its flags with it before anything heavy is
imported. The modules that call a world (`remote_calls`, `remote_connection`, `remote_plan`,
`remote_world`) take their timeouts and retries from one `WorldCallPolicy`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ard_pp.errors import InvalidInputError

SCHEME = "grpc://"


def parse_endpoint(text: str) -> str:
    """ "host:port" of "host:port" or "grpc://host:port".

    Raises:
      ValueError: no host, a port that is not a number in 1..65535, or a path after the port.
    """
    endpoint = text.removeprefix(SCHEME)
    host, _, port = endpoint.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536 or "/" in endpoint or "://" in endpoint:
        raise ValueError(f"a world endpoint is HOST:PORT or grpc://HOST:PORT, got {text[:200]!r}")
    return endpoint


def endpoint_of(world_name: str) -> str | None:
    """ "host:port" of a "grpc://host:port" world name, or None for an installed world's name.

    Raises:
      InvalidInputError: a grpc:// name without a host and a numeric port (field "world").
    """
    if not world_name.startswith(SCHEME):
        return None
    try:
        return parse_endpoint(world_name)
    except ValueError:
        raise InvalidInputError(
            f"a remote world is named grpc://HOST:PORT, got {world_name[:200]!r}", field="world"
        ) from None


@dataclass(frozen=True)
class WorldCallPolicy:
    """How long the service waits for a world, and how often it asks again while it is down.

    Every WorldService call is idempotent by contract, so every one (DescribeWorld, GetEnvironments,
    Plan, RenderEnvironment) is retried while the world answers UNAVAILABLE: `retries` more
    attempts, pausing `backoff_s`, then twice as long each time, at most `max_backoff_s`. No call
    outlives the deadline of the client's call that caused it. `ard serve` sets every field
    (`--world-retries`, `--world-retry-backoff`, `--world-retry-max-backoff`, `--world-call-timeout`,
    `--world-plan-timeout`, `--world-render-timeout`).

    Attributes:
      retries: further attempts after an UNAVAILABLE answer (0: none).
      backoff_s: the pause before the first retry, seconds.
      max_backoff_s: the longest pause between two attempts, seconds.
      call_timeout_s: the longest one DescribeWorld or GetEnvironments call may take, seconds.
      plan_timeout_s: the longest one Plan request (its whole reply stream) may take, seconds.
      render_timeout_s: the longest one RenderEnvironment call may take, seconds.
    """

    retries: int = 4
    backoff_s: float = 0.2
    max_backoff_s: float = 2.0
    call_timeout_s: float = 30.0
    plan_timeout_s: float = 300.0
    render_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")
        for name in ("backoff_s", "max_backoff_s", "call_timeout_s", "plan_timeout_s", "render_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0 and (value > 0 or "backoff" in name)):
                raise ValueError(f"{name} must be a finite number of seconds (> 0 for timeouts), got {value}")

    def pause(self, attempt: int) -> float:
        """Seconds to wait after failed attempt `attempt` (0-based) before the next one."""
        return min(self.max_backoff_s, self.backoff_s * 2.0**attempt)

    @property
    def retry_window_s(self) -> float:
        """The total pause before an unavailable world is given up (3.0 s with the defaults)."""
        return sum(self.pause(attempt) for attempt in range(self.retries))
