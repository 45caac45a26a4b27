"""Fixtures that boot the real server (`ard serve`) on a free port and talk to it over real channels."""

import os
import tempfile

import pytest
from server_helpers import start_server

# Every server the tests start shares one JAX compilation cache: a function compiled by one is
# loaded by the next (what `ard serve` does across restarts by default, beside its database).
os.environ.setdefault("ARD_COMPILATION_CACHE", os.path.join(tempfile.gettempdir(), "ard-pp-tests-jax-cache"))


@pytest.fixture(scope="session")
def server(tmp_path_factory):
    running = start_server(str(tmp_path_factory.mktemp("db") / "ard.sqlite"))
    yield running
    running.stop()


@pytest.fixture()
def client(server):
    from ard_pp_service.client import ArdClient

    with ArdClient(server.address) as connection:
        yield connection
