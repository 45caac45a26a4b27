"""Fixtures that boot the real server (`ard serve`) on a free port and talk to it over real channels."""

import pytest

from .server_helpers import start_server

# Every server the tests start shares the run's JAX compilation cache (ARD_COMPILATION_CACHE, set by
# tests/conftest.py): a function compiled by one is loaded by the next, as `ard serve` does across
# restarts by default, beside its database.


@pytest.fixture(scope="session")
def server(tmp_path_factory):
    # No warm-up: each test compiles what it uses (test_service checks the warm-up on its own server).
    running = start_server(str(tmp_path_factory.mktemp("db") / "ard.sqlite"), "--warm-up", "none")
    yield running
    running.stop()


@pytest.fixture()
def client(server):
    from ard_pp_service.client import ArdClient

    with ArdClient(server.address) as connection:
        yield connection
