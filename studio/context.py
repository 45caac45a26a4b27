"""What every request handler reaches: the studio's settings, its service client and its store."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from fastapi import Request

from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_studio.rpc import ServiceClient
from ard_pp_studio.storage import StudioStore


@dataclass(frozen=True)
class StudioSettings:
    """How the studio runs.

    Attributes:
      service: "HOST:PORT" of the RewardDesignService.
      home: the studio's folder (its store, `studio.sqlite`, lives there).
      admin_token: the admin's bearer token.
      service_token: the bearer token sent to the service, or None.
      reason_samples: posterior draws planned on a proposed environment for its reason.
    """

    service: str
    home: Path
    admin_token: str
    service_token: str | None = None
    reason_samples: int = 6
    store_name: str = field(default="studio.sqlite")

    @property
    def store_path(self) -> Path:
        return self.home / self.store_name


@dataclass
class StudioContext:
    """The running studio's parts (made in the app's lifespan, inside the event loop)."""

    settings: StudioSettings
    service: ServiceClient
    store: StudioStore
    # ListWorlds' answer by world name, asked once (the service's installed worlds do not change
    # while it runs).
    worlds: dict[str, pb.WorldInfo] = field(default_factory=dict)


async def studio_of(request: Request) -> StudioContext:
    """The studio a request reached (a FastAPI dependency)."""
    context: StudioContext = request.app.state.studio
    return context
