"""The studio's test fixtures: a real `ard serve` and a real `ard studio` on free ports (one each per
test process), and Playwright's browser fixtures (browser_fixtures) for the page's tests."""

from __future__ import annotations

import secrets
from collections.abc import Iterator

import pytest

from ard_pp_service.launcher import SMALL_SESSION, RunningServer, start_server

from .browser_fixtures import *  # noqa: F401,F403
from .studio_stack import Studio, start_studio

SIZES = ("num_particles", "num_normalisers", "num_candidates", "num_proposal_particles", "rejuvenation_steps")
# Small enough that a proposal takes seconds: the tests check the studio, not the inference. The
# service tests' session sizes (SMALL_SESSION, as test_studies' sessions), so in a run the studio's
# service loads the Lavaland programs the rpc servers compiled (inference, proposals: same shapes
# and static settings) instead of compiling its own.
SMALL_DESIGN = {
    "world": "lavaland",
    **{name: SMALL_SESSION[name] for name in SIZES},
    "seed": 3,
}


@pytest.fixture(scope="session")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[RunningServer]:
    """`ard serve` over a temporary database, nothing compiled up front (each world on first use). It
    and the studios' own services share the run's JAX compilation cache (ARD_COMPILATION_CACHE, set
    by tests/conftest.py), so what one compiled the next loads."""
    folder = tmp_path_factory.mktemp("studio-service")
    server = start_server(str(folder / "ard.sqlite"), "--warm-up", "none")
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="session")
def admin_token() -> str:
    return secrets.token_urlsafe(16)


@pytest.fixture(scope="session")
def studio(service: RunningServer, admin_token: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    """`ard studio` over the service, with a temporary home (its store) and a known admin token."""
    home = tmp_path_factory.mktemp("studio-home")
    # "--admin-token=T": a token may start with "-", which argparse would take for an option.
    running = start_studio(str(home), "--service", service.address, f"--admin-token={admin_token}")
    try:
        yield running
    finally:
        running.stop()
