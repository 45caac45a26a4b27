"""Token auth and per-token visibility, TLS, the Node.js client's whole design loop, and the
generated code being fresh."""

import filecmp
import os
import shutil
import subprocess
import sys

import grpc
import pytest

from ard_pp_service.client import ArdClient

from .server_helpers import ROOT, SMALL_SESSION, TRUE_PROXY, start_server


@pytest.fixture(scope="module")
def token_server(tmp_path_factory):
    folder = tmp_path_factory.mktemp("auth")
    (folder / "tokens").write_text("beta\n")  # tokens from a file (not visible in ps) and from flags
    tokens = ("--token", "alpha", "--token-file", str(folder / "tokens"))
    running = start_server(str(folder / "ard.sqlite"), *tokens, "--warm-up", "none")  # healthy() at once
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


def test_a_token_needs_the_bearer_scheme(token_server):
    with ArdClient(token_server.address) as client:
        client.metadata = (("authorization", "alpha"),)  # the right token, without "Bearer "
        with pytest.raises(grpc.RpcError) as error:
            client.list_sessions()
        assert error.value.code() == grpc.StatusCode.UNAUTHENTICATED
    with ArdClient(token_server.address, token="alpha") as client:
        client.list_sessions()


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
    planner = ["--planner", "quick"] if world == "highway" else []  # the client, not the default planner
    result = subprocess.run(
        ["node", os.path.join(ROOT, "clients", "node", "design_loop.js"), server.address, "--world", world, *planner],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"design loop ok ({world}" in result.stdout


def test_generated_code_is_fresh(tmp_path):
    subprocess.run(["bash", os.path.join(ROOT, "scripts", "gen-protos"), str(tmp_path)], check=True, cwd=ROOT,
                   env={**os.environ, "PY": sys.executable})  # fmt: skip
    names = sorted(os.listdir(tmp_path))
    assert {"ard_pb2.py", "ard_pb2_grpc.py", "world_pb2.py", "ard.proto", "world.proto"} <= set(names)
    for name in names:
        committed = os.path.join(ROOT, "service", "ard", "v1", name)
        assert filecmp.cmp(tmp_path / name, committed, shallow=False), f"{committed} is stale: run `make protos`"


def test_the_proto_passes_buf_lint_and_stays_compatible_with_v1():
    buf = os.path.join(ROOT, "clients", "node", "node_modules", ".bin", "buf")
    assert os.path.exists(buf), "buf comes with the Node.js packages (make test runs npm ci in clients/node)"
    lint = subprocess.run([buf, "lint"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert lint.returncode == 0, lint.stdout + lint.stderr
    # The reshaped v1, frozen as an image: from here on only compatible changes.
    image = os.path.join("protos", "ard-v1-image.binpb")
    breaking = subprocess.run(
        [buf, "breaking", "--against", image], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert breaking.returncode == 0, breaking.stdout + breaking.stderr


def test_a_port_in_use_is_one_clear_line(server, tmp_path):
    port = server.address.rsplit(":", 1)[1]
    command = [sys.executable, "-m", "ard_pp.cli", "serve", "--port", port, "--db", str(tmp_path / "a.sqlite")]
    result = subprocess.run([*command, "--no-warmup"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and f"cannot start on 127.0.0.1:{port}" in result.stderr
    assert "Traceback" not in result.stderr
