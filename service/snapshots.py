"""Snapshots of a session's whole design state, so a restart restores it instead of replaying it.

A snapshot is the pickled `ard_pp.design.DesignSession` (evidence with every planned normaliser,
observations, posterior, history) with its world (and the world's planner settings) left out:
they are written as references (name and active features; a planner preset also by its name) and
resolved again on load, through the server's `WorldCatalog` (a remote world's connection is the
server's, not the snapshot's).
The blob carries a format tag; a snapshot that cannot be read (another format, a changed class)
is ignored and the session is replayed from its stored updates instead, which gives the same state.
"""

from __future__ import annotations

import io
import logging
import pickle
import zlib
from collections.abc import Callable
from typing import IO

from ard_pp import design
from ard_pp.env import World

log = logging.getLogger(__name__)
TAG = b"ard-design-state-v1\n"
# A world reference: ("world" or "planner", world name, active features), the planner being the
# world's default; a planner preset's: ("planner", world name, active features, preset name).
Reference = tuple[str, str, tuple[str, ...]] | tuple[str, str, tuple[str, ...], str]
# (name, features) -> the world, as the server resolves session worlds.
ResolveWorld = Callable[[str, tuple[str, ...]], World]


class _Pickler(pickle.Pickler):
    def __init__(self, file: IO[bytes], world: World) -> None:
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self.world = world

    def persistent_id(self, obj: object) -> Reference | None:
        if obj is self.world:
            return ("world", obj.name, tuple(obj.features))
        if obj is self.world.default_planner:  # planner settings may hold closures (optax)
            return ("planner", self.world.name, tuple(self.world.features))
        for name, preset in self.world.planner_presets.items():  # a session's chosen preset
            if obj is preset:
                return ("planner", self.world.name, tuple(self.world.features), name)
        return None


class _Unpickler(pickle.Unpickler):
    def __init__(self, file: IO[bytes], resolve_world: ResolveWorld) -> None:
        super().__init__(file)
        self.resolve_world = resolve_world

    def persistent_load(self, pid: Reference) -> object:
        kind, name, features = pid[:3]
        if kind == "world":
            return self.resolve_world(name, features)
        if kind == "planner":
            world = self.resolve_world(name, features)
            return world.default_planner if len(pid) == 3 else world.planner_presets[pid[3]]
        raise pickle.UnpicklingError(f"unknown reference {kind!r}")


def state_to_bytes(state: design.DesignSession) -> bytes:
    """A compressed snapshot of `state` (its world by reference)."""
    buffer = io.BytesIO()
    _Pickler(buffer, state.world).dump(state)
    return TAG + zlib.compress(buffer.getvalue(), 3)


def state_from_bytes(blob: bytes, resolve_world: ResolveWorld, version: int) -> design.DesignSession | None:
    """The state of a snapshot at `version`, or None where it cannot be used (then: replay).

    Args:
      blob: what `state_to_bytes` wrote.
      resolve_world: (name, features) -> the world, as the server resolves session worlds.
      version: the version the session is at; a snapshot of another is not used.
    """
    if not blob.startswith(TAG):
        return None
    try:
        state = _Unpickler(io.BytesIO(zlib.decompress(blob[len(TAG) :])), resolve_world).load()
    except Exception:  # an older format or a changed class: replaying is always possible
        log.warning("a stored snapshot could not be read; replaying the session's updates", exc_info=True)
        return None
    if not isinstance(state, design.DesignSession) or state.version != version:
        return None
    if state.config.world != state.evidence.world:  # written before add_feature kept the two as one
        return None
    return state
