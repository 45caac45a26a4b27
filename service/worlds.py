"""The worlds a server can reach: installed ones by name, remote ones only where the operator allowed.

A session names its world: an installed world ("highway", "lavaland", ... `ard worlds`) or a
WorldService endpoint "grpc://HOST:PORT". The server dials an endpoint only if it was started with
`--allow-world-endpoint HOST:PORT` (or `grpc://HOST:PORT`): a client can never make the server connect
somewhere of its choosing (PermissionDenied, checked before anything is dialled).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, field

from ard_pp.env import World, make_world
from ard_pp_service.remote_world import RemoteWorld, WorldCallPolicy, WorldConnection, endpoint_of

# Installed worlds kept by (name, active features), shared by every session on them: a world is a
# frozen value, but its lazily made sets are not free (Lavaland's 20,000 candidate maps take 45 ms)
# and would otherwise be made again for each session, on the event loop of the call that first
# needs them.
MAX_SHARED_WORLDS = 32


class EndpointNotAllowed(Exception):
    """A session named a world endpoint the operator did not allow (PERMISSION_DENIED)."""


@dataclass
class WorldCatalog:
    """Resolves world names; one shared connection per allowed endpoint.

    Attributes:
      allowed_endpoints: "host:port" endpoints sessions may name as grpc://host:port.
      token: bearer token sent to every world endpoint (None: none).
      root_certificates: PEM roots for TLS to the worlds (None: plaintext).
      policy: timeouts and retries of every call to a world.
    """

    allowed_endpoints: tuple[str, ...] = ()
    token: str | None = None
    root_certificates: bytes | None = None
    policy: WorldCallPolicy = field(default_factory=WorldCallPolicy)
    _connections: dict[str, WorldConnection] = field(default_factory=dict, repr=False)
    _installed: OrderedDict[tuple[str, tuple[str, ...]], World] = field(default_factory=OrderedDict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def check_allowed(self, name: str) -> str | None:
        """The endpoint of a remote world name (None for installed worlds).

        Raises:
          ValueError: a malformed grpc:// name. EndpointNotAllowed: an endpoint not allowed.
        """
        endpoint = endpoint_of(name)
        if endpoint is not None and endpoint not in self.allowed_endpoints:
            allowed = ", ".join(self.allowed_endpoints) or "none"
            raise EndpointNotAllowed(
                f"world endpoint {endpoint[:200]!r} is not allowed on this server (allowed: {allowed}); "
                "the operator allows one with `ard serve --allow-world-endpoint HOST:PORT`"
            )
        return endpoint

    def resolve(self, name: str, features: tuple[str, ...] | None = None) -> World:
        """The world `name` with active `features` (the world's defaults when empty)."""
        endpoint = self.check_allowed(name)
        if endpoint is None:
            return self._installed_world(name, tuple(features or ()))
        with self._lock:
            connection = self._connections.get(endpoint)
            if connection is None:
                connection = WorldConnection(
                    endpoint, token=self.token, root_certificates=self.root_certificates, policy=self.policy
                )
                self._connections[endpoint] = connection
        return RemoteWorld(endpoint, tuple(features or connection.description.features), connection)

    def _installed_world(self, name: str, features: tuple[str, ...]) -> World:
        """The one shared instance of an installed world (the most recently used MAX_SHARED_WORLDS);
        its default features named or not (a snapshot names them) give the same instance."""
        with self._lock:
            world = self._installed.get((name, features))
            if world is not None:
                self._installed.move_to_end((name, features))
                return world
        made: World = make_world(name, features or None)  # outside the lock: a plug-in world may take its time
        keys = [(name, tuple(made.features))] + ([(name, features)] if features != tuple(made.features) else [])
        with self._lock:
            shared = self._installed.get(keys[0], made)  # another thread's, if it was first
            for key in keys:
                self._installed[key] = shared
                self._installed.move_to_end(key)
            while len(self._installed) > MAX_SHARED_WORLDS:
                self._installed.popitem(last=False)
        return shared

    def close(self) -> None:
        with self._lock:
            for connection in self._connections.values():
                connection.close()
            self._connections.clear()
