"""Token auth and per-token visibility, TLS, the Node.js client's whole design loop, and the
generated code being fresh."""

import filecmp
import os
import shutil
import subprocess
import sys

import grpc
import pytest
from server_helpers import ROOT, SMALL_SESSION, TRUE_PROXY, start_server

from service.client import ArdClient


@pytest.fixture(scope="module")
def token_server(tmp_path_factory):
    running = start_server(str(tmp_path_factory.mktemp("auth") / "ard.sqlite"), "--token", "alpha", "--token", "beta")
    yield running
    running.stop()


def test_calls_without_a_valid_token_are_unauthenticated(token_server):
    for token in (None, "wrong"):
        with ArdClient(token_server.address, token=token) as client:
            with pytest.raises(grpc.RpcError) as error:
                client.list_sessions()
            assert error.value.code() == grpc.StatusCode.UNAUTHENTICATED
            assert "token" in error.value.details()
            with pytest.raises(grpc.RpcError) as error:
                list(client.propose_environment_stream("any"))
            assert error.value.code() == grpc.StatusCode.UNAUTHENTICATED
            assert client.healthy()  # health checking needs no token


def test_a_session_is_visible_only_to_its_token(token_server):
    with ArdClient(token_server.address, token="alpha") as alpha, ArdClient(token_server.address, token="beta") as beta:
        session = alpha.create_session(**SMALL_SESSION).session_id
        assert session in [s.session_id for s in alpha.list_sessions()]
        assert session not in [s.session_id for s in beta.list_sessions()]
        with pytest.raises(grpc.RpcError) as error:
            beta.get_session(session)
        assert error.value.code() == grpc.StatusCode.NOT_FOUND
        with pytest.raises(grpc.RpcError) as error:
            beta.update_belief(session, TRUE_PROXY, ["env-0"])
        assert error.value.code() == grpc.StatusCode.NOT_FOUND


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command to make a certificate")
def test_tls(tmp_path):
    key, cert = tmp_path / "key.pem", tmp_path / "cert.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", key, "-out", cert, "-days", "1",
         "-subj", "/CN=localhost", "-addext", "subjectAltName=DNS:localhost,IP:127.0.0.1"],
        check=True, capture_output=True,
    )  # fmt: skip
    running = start_server(str(tmp_path / "ard.sqlite"), "--tls-cert", str(cert), "--tls-key", str(key), "--no-warmup")
    try:
        with ArdClient(running.address, root_certificates=cert.read_bytes()) as client:
            assert client.healthy()
            assert client.create_session(**SMALL_SESSION).session_id
        with ArdClient(running.address) as plaintext:  # a plaintext client cannot talk to a TLS server
            with pytest.raises(grpc.RpcError):
                plaintext.healthy(timeout=3)
    finally:
        running.stop()


@pytest.mark.parametrize("world", ["highway", "lavaland"])
def test_the_node_client_drives_a_design_loop(server, world):
    node_modules = os.path.join(ROOT, "clients", "node", "node_modules")
    if shutil.which("node") is None or not os.path.isdir(node_modules):
        pytest.fail("Node.js and clients/node/node_modules are required (make installs them with npm ci)")
    result = subprocess.run(
        ["node", os.path.join(ROOT, "clients", "node", "design_loop.js"), server.address, "--world", world],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"design loop ok ({world}" in result.stdout


def test_generated_code_is_fresh(tmp_path):
    proto = os.path.join("service", "ard", "v1", "ard.proto")
    subprocess.run(
        [sys.executable, "-m", "grpc_tools.protoc", "-I", "protos", f"--python_out={tmp_path}",
         f"--grpc_python_out={tmp_path}", f"--pyi_out={tmp_path}", os.path.join("protos", proto)],
        check=True, cwd=ROOT,
    )  # fmt: skip
    for name in ("ard_pb2.py", "ard_pb2_grpc.py", "ard_pb2.pyi"):
        generated = tmp_path / "service" / "ard" / "v1" / name
        committed = os.path.join(ROOT, "service", "ard", "v1", name)
        assert filecmp.cmp(generated, committed, shallow=False), f"{committed} is stale: run `make protos`"
