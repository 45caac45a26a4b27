"""The studio's HTTP API against a real `ard serve`, over real HTTP (docs/studio-api.md)."""

from __future__ import annotations

import http.client
import json
import re
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from ard_pp_service.client import ArdClient
from ard_pp_service.launcher import RunningServer, start_server
from ard_pp_studio.storage import StudioStore
from ard_pp_studio.studies import StudyConfig

from .conftest import SMALL_DESIGN
from .studio_stack import ApiError, Studio, start_studio

LAVALAND_FEATURES = ["target", "dirt", "grass", "lava"]
# Proxies: one that goes for the target, one that would rather stand on grass than walk on dirt (each
# step on dirt or grass costs its weight; the initial environments have no lava).
BOLD = {"target": 2.0, "dirt": 0.5, "grass": 0.5, "lava": 0.01}
CAREFUL = {"target": 0.05, "dirt": 5.0, "grass": 0.01, "lava": 50.0}


def raw(
    studio: Studio, method: str, path: str, body: bytes | None = None, headers: dict[str, str] | None = None
) -> tuple[int, dict[str, str], bytes]:
    """One request exactly as given: status, headers (lower-case names) and the body's bytes."""
    req = urllib.request.Request(studio.base_url + path, data=body, method=method, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=60) as answer:
            return answer.status, {k.lower(): v for k, v in answer.headers.items()}, answer.read()
    except urllib.error.HTTPError as error:
        return error.code, {k.lower(): v for k, v in error.headers.items()}, error.read()


def refused(studio: Studio, method: str, path: str, body: Any = None, token: str | None = None) -> ApiError:
    """The ApiError of a request that must be refused."""
    with pytest.raises(ApiError) as caught:
        studio.api(method, path, body, token)
    return caught.value


def create(studio: Studio, **overrides: Any) -> dict[str, Any]:
    design: dict[str, Any] = studio.api("POST", "/api/designs", {**SMALL_DESIGN, **overrides})
    return design


def events(studio: Studio, design_id: str, body: dict[str, Any]) -> list[tuple[str, Any]]:
    return list(studio.events(f"/api/designs/{design_id}/proposals", body))


def test_importing_the_studio_imports_no_jax() -> None:
    code = (
        "import sys\n"
        "import ard_pp_studio.app, ard_pp_studio.cli, ard_pp_studio.launcher\n"
        "import ard_pp_studio.export, ard_pp_studio.report\n"
        "import ard_pp.cli\n"
        "science = sorted(m for m in sys.modules if m == 'jax' or m.startswith(('jax.', 'ard_pp.')))\n"
        "assert science == ['ard_pp.cli'], science\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_ard_studio_help_is_instant_and_ard_help_lists_it() -> None:
    code = (
        "import sys\n"
        "from ard_pp.cli import main\n"
        "try:\n"
        "    main(['studio', '--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = [m for m in ('jax', 'numpy', 'grpc', 'uvicorn', 'fastapi') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "--service HOST:PORT" in result.stdout, result.stderr
    listing = subprocess.run([sys.executable, "-m", "ard_pp.cli", "--help"], capture_output=True, text=True)
    assert "studio" in listing.stdout


def test_a_public_host_needs_an_explicit_admin_token(tmp_path: Path) -> None:
    args = [sys.executable, "-m", "ard_pp.cli", "studio", "--host", "0.0.0.0", "--home", str(tmp_path)]
    result = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "--admin-token" in result.stderr


def test_the_studios_connections_send_small_writes_at_once() -> None:
    """Nagle's algorithm is off on the connections the studio's listener accepts: with it on, an
    answer's body (written after its headers) waited for the browser's delayed ACK, ~40 ms a plan."""
    import asyncio

    from ard_pp_studio.launcher import bind

    async def accept_one() -> int:
        listener = bind("127.0.0.1", 0)
        accepted: asyncio.Future[int] = asyncio.get_running_loop().create_future()

        def connected(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            connection = writer.get_extra_info("socket")
            accepted.set_result(connection.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))
            writer.close()

        server = await asyncio.start_server(connected, sock=listener)
        async with server:
            _, writer = await asyncio.open_connection(*listener.getsockname()[:2])
            nodelay = await asyncio.wait_for(accepted, 10)
            writer.close()
        return nodelay

    assert asyncio.run(accept_one()) != 0


def test_worlds(studio: Studio) -> None:
    worlds = {w["name"]: w for w in studio.api("GET", "/api/worlds")["worlds"]}
    lavaland = worlds["lavaland"]
    assert lavaland["features"] == LAVALAND_FEATURES
    assert lavaland["has_scene"] and lavaland["can_render"] and lavaland["horizon"] > 0
    assert lavaland["task_dim"] == 102 and "near_lava" in lavaland["extra_features"]


def test_tokens_are_required(studio: Studio) -> None:
    status, _, body = raw(studio, "GET", "/api/worlds")
    assert status == 401 and json.loads(body)["error"]["field"] is None
    for header in ("Bearer wrong", f"Basic {studio.admin_token}", "Bearer "):
        status, _, _ = raw(studio, "GET", "/api/worlds", headers={"Authorization": header})
        assert status == 401, header
    # A cookie is no credential.
    status, _, _ = raw(studio, "GET", "/api/worlds", headers={"Cookie": f"token={studio.admin_token}"})
    assert status == 401
    assert raw(studio, "GET", "/api/health")[0] == 200  # health says nothing but "up"


def test_state_changes_need_json_from_the_studios_own_origin(studio: Studio) -> None:
    auth = {"Authorization": f"Bearer {studio.admin_token}"}
    body = json.dumps({"world": "lavaland", "num_particles": 0}).encode()  # invalid: 400 once let through
    for content_type in ("application/x-www-form-urlencoded", "text/plain", "multipart/form-data; boundary=x"):
        status, _, answer = raw(studio, "POST", "/api/designs", body, {**auth, "Content-Type": content_type})
        assert status == 403, content_type
        assert "application/json" in json.loads(answer)["error"]["message"]
    status, _, _ = raw(studio, "POST", "/api/designs", body, auth)  # no content type at all
    assert status == 403
    json_headers = {**auth, "Content-Type": "application/json"}
    status, _, answer = raw(studio, "POST", "/api/designs", body, {**json_headers, "Origin": "http://evil.example"})
    assert status == 403 and "Origin" in json.loads(answer)["error"]["message"]
    # The studio's own origin (and no Origin at all, as from a script) passes on to validation; so does
    # the https:// origin of a TLS proxy on this machine that says so (X-Forwarded-Proto).
    own = studio.base_url
    behind_proxy = {**json_headers, "Origin": own.replace("http://", "https://"), "X-Forwarded-Proto": "https"}
    status, _, _ = raw(studio, "POST", "/api/designs", body, {**json_headers, "Origin": behind_proxy["Origin"]})
    assert status == 403
    for headers in ({**json_headers, "Origin": own}, json_headers, behind_proxy):
        status, _, answer = raw(studio, "POST", "/api/designs", body, headers)
        assert status == 400 and json.loads(answer)["error"]["field"] == "body.num_particles"


def test_security_headers_and_the_front_end(studio: Studio) -> None:
    for path in ("/api/health", "/"):
        status, headers, _ = raw(studio, "GET", path)
        assert status == 200, path
        policy = headers["content-security-policy"]
        assert "default-src 'self'" in policy and "script-src 'self'" in policy and "unsafe-inline" not in policy
        assert headers["x-content-type-options"] == "nosniff"
    status, headers, page = raw(studio, "GET", "/")
    assert headers["content-type"].startswith("text/html") and headers["cache-control"] == "no-cache"
    assert b"<script" in page
    modules = sorted(p.name for p in (Path(__file__).parents[2] / "studio" / "static").glob("*.js"))
    assert modules, "studio/static has no ES modules"
    status, headers, _ = raw(studio, "GET", f"/{modules[0]}")
    assert status == 200 and headers["content-type"].startswith("text/javascript")
    etag = headers["etag"]
    assert raw(studio, "GET", f"/{modules[0]}", headers={"If-None-Match": etag})[0] == 304
    assert raw(studio, "GET", "/api/health")[1]["cache-control"] == "no-store"
    for path in ("/../storage.py", "/%2e%2e/storage.py", "/nothing.js"):
        assert raw(studio, "GET", path)[0] == 404, path
    status, _, answer = raw(studio, "GET", "/api/nothing", headers={"Authorization": f"Bearer {studio.admin_token}"})
    assert status == 404 and "error" in json.loads(answer)


def test_validation_errors_name_their_field(studio: Studio) -> None:
    cases = [
        ({"world": "lavaland", "num_particles": -3}, "body.num_particles"),
        ({"world": "lavaland", "mode": "sideways"}, "body.mode"),
        ({"world": "lavaland", "colour": "red"}, "body.colour"),
        ({}, "body.world"),
        ({"world": "lavaland", "features": ["target", "wings"]}, "body.features.1"),  # the service's check
        ({"world": "atlantis"}, "body.world"),  # the service's check
    ]
    for body, field in cases:
        error = refused(studio, "POST", "/api/designs", body)
        assert error.status == 400, body
        assert error.body["error"]["field"] == field, (body, error.body)
        assert error.body["error"]["message"]


def test_a_design_from_creation_to_proposal(studio: Studio) -> None:
    design = create(studio)
    did = design["id"]
    assert design["world"] == "lavaland" and design["mode"] == "independent" and design["owner"] == "admin"
    assert design["features"] == LAVALAND_FEATURES and design["version"] == 0 and design["has_scene"]
    assert design["prior_low"] == -15 and design["prior_high"] == 15
    assert design["current_environment_id"] == "env-0" == design["environments"][0]["id"]
    assert len(design["environments"][0]["task"]) == 102
    assert design["answers"] == [] and design["rounds"] == [] and design["proposal"] is None
    assert did in {d["id"] for d in studio.api("GET", "/api/designs")["designs"]}

    scene = studio.api("GET", f"/api/designs/{did}/scene?environment_id=env-0")["scene"]
    assert scene["view"]["width"] > 0 and scene["horizon"] > 0
    assert {s["kind"] for s in scene["shapes"]} <= {"rect", "polygon", "polyline", "circle", "text"}
    assert any(s["label"] == "target" for s in scene["shapes"]) and any(s["label"] == "dirt" for s in scene["shapes"])
    assert scene["shapes"][0]["kind"] == "rect" and len(scene["shapes"][0]["points"]) == 4

    # Weights move the plan: to the target, or onto the nearest grass.
    plans = {}
    for name, weights in (("bold", BOLD), ("careful", CAREFUL)):
        answer = studio.api("POST", f"/api/designs/{did}/plan", {"environment_ids": ["env-0"], "weights": weights})
        (plan,) = answer["plans"]
        assert plan["environment_id"] == "env-0" and len(plan["positions"]) == scene["horizon"] + 1
        assert set(plan["features"]) == set(LAVALAND_FEATURES) and answer["compute_ms"] > 0
        plans[name] = plan
    assert plans["bold"]["positions"] != plans["careful"]["positions"]
    assert plans["careful"]["features"]["target"] < plans["bold"]["features"]["target"]

    # An answer: the service's version and the posterior summary of the round, kept by the studio.
    answered = studio.api("POST", f"/api/designs/{did}/answers", {"environment_id": "env-0", "proxy": BOLD})
    assert answered["version"] == 1
    assert answered["answers"] == [{"version": 1, "environment_ids": ["env-0"], "proxy": BOLD, "add_feature": ""}]
    (round_1,) = answered["rounds"]
    summary = round_1["summary"]
    assert round_1["version"] == 1 and summary["num_observations"] == 1
    assert [row["feature"] for row in summary["features"]] == LAVALAND_FEATURES
    assert all(row["interval_low"] <= row["mean"] <= row["interval_high"] for row in summary["features"])
    stale = refused(
        studio, "POST", f"/api/designs/{did}/answers", {"environment_id": "env-0", "proxy": BOLD, "expected_version": 0}
    )
    assert stale.status == 409

    # The proposal: progress events, then the proposal with its reason.
    stream = events(studio, did, {"acquisition": "max_info"})
    kinds = [kind for kind, _ in stream]
    assert kinds[-1] == "proposal" and set(kinds[:-1]) == {"progress"} and len(kinds) >= 2
    progress = [data for kind, data in stream if kind == "progress"]
    assert progress[-1]["done"] == progress[-1]["total"] > 0
    assert [p["done"] for p in progress] == sorted(p["done"] for p in progress)
    proposal = stream[-1][1]
    assert proposal["acquisition"] == "max_info" and proposal["version"] == 1
    assert proposal["environment_id"] not in {"env-0"} and proposal["score"] == pytest.approx(proposal["score"])
    assert len(proposal["samples"]) == 6
    assert all(len(s["positions"]) == scene["horizon"] + 1 for s in proposal["samples"])
    assert [s["label"] for s in proposal["samples"]] == [f"posterior {i}" for i in range(6)]
    assert [s["feature"] for s in proposal["spreads"]] == LAVALAND_FEATURES
    largest = max(s["relative_spread"] for s in proposal["spreads"])
    spread_of = {s["feature"]: s["relative_spread"] for s in proposal["spreads"]}
    assert proposal["targets"] and spread_of[proposal["targets"][0]] == largest
    assert all(0 <= s["relative_spread"] <= 1 for s in proposal["spreads"])

    state = studio.api("GET", f"/api/designs/{did}")
    assert state["proposal"] == proposal and state["current_environment_id"] == proposal["environment_id"]
    assert proposal["environment_id"] in {e["id"] for e in state["environments"]}

    # Planning on every environment so far at once, with posterior draws and their spreads.
    ids = [e["id"] for e in state["environments"]][:2] + [proposal["environment_id"]]
    answer = studio.api(
        "POST", f"/api/designs/{did}/plan", {"environment_ids": ids, "weights": CAREFUL, "posterior_samples": 2}
    )
    assert [p["environment_id"] for p in answer["plans"][: len(ids)]] == ids
    assert [p["label"] for p in answer["plans"][len(ids) :]] == ["posterior 0", "posterior 1"] * len(ids)
    assert set(answer["spreads"]) == set(ids) and answer["version"] == 1


def test_service_errors_name_the_request_field(studio: Studio) -> None:
    did = create(studio)["id"]
    cases = [
        ("answers", {"environment_id": "env-0", "proxy": {**BOLD, "lava": -1.0}}, 400, "body.proxy.lava"),
        ("answers", {"environment_id": "env-0", "proxy": {"target": 1.0}}, 400, "body.proxy.dirt"),
        ("answers", {"environment_id": "env-99", "proxy": BOLD}, 400, "body.environment_id"),
        ("plan", {"environment_ids": ["env-0", "env-77"], "weights": BOLD}, 400, "body.environment_ids.1"),
        ("plan", {"environment_ids": ["env-0"], "weights": {**BOLD, "wings": 1.0}}, 400, "body.weights.wings"),
        ("plan", {"environment_ids": [], "weights": BOLD}, 400, "body.environment_ids"),
        (
            "plan",
            {"environment_ids": ["env-0"], "weights": BOLD, "posterior_samples": 65},
            400,
            "body.posterior_samples",
        ),
    ]
    for path, body, status, field in cases:
        error = refused(studio, "POST", f"/api/designs/{did}/{path}", body)
        assert (error.status, error.body["error"]["field"]) == (status, field), (body, error.body)
    # Max-info needs an observation first: the service's FAILED_PRECONDITION, as an HTTP status.
    error = refused(studio, "POST", f"/api/designs/{did}/proposals", {"acquisition": "max_info"})
    assert error.status == 412
    assert refused(studio, "GET", "/api/designs/no-such-design").status == 404
    assert refused(studio, "GET", f"/api/designs/{did}/scene?environment_id=env-42").status == 400
    assert refused(studio, "GET", f"/api/designs/{did}/scene").body["error"]["field"] == "query.environment_id"


def test_png_fallback(studio: Studio) -> None:
    did = create(studio)["id"]
    weights = json.dumps(BOLD)
    auth = {"Authorization": f"Bearer {studio.admin_token}"}
    status, headers, png = raw(
        studio,
        "GET",
        f"/api/designs/{did}/png?environment_id=env-0&weights={urllib.request.quote(weights)}",
        None,
        auth,
    )
    assert status == 200 and headers["content-type"] == "image/png" and png.startswith(b"\x89PNG")
    status, _, body = raw(
        studio, "GET", f"/api/designs/{did}/png?environment_id=env-0&weights=%7B%22lava%22%3A-1%7D", None, auth
    )
    assert status == 400 and json.loads(body)["error"]["field"] == "query.weights.lava"


def test_joint_answers_count_for_every_environment_so_far(studio: Studio) -> None:
    did = create(studio, mode="joint")["id"]
    studio.api("POST", f"/api/designs/{did}/answers", {"environment_id": "env-0", "proxy": BOLD})
    proposal = [d for k, d in events(studio, did, {"acquisition": "random"}) if k == "proposal"][0]
    new = proposal["environment_id"]
    state = studio.api("POST", f"/api/designs/{did}/answers", {"environment_id": new, "proxy": CAREFUL})
    assert state["mode"] == "joint" and state["version"] == 2
    assert state["answers"][1]["environment_ids"][-1] == new and "env-0" in state["answers"][1]["environment_ids"]
    assert [r["version"] for r in state["rounds"]] == [1, 2]


def test_a_random_proposal_before_any_answer_has_no_reason_yet(studio: Studio) -> None:
    did = create(studio)["id"]
    stream = events(studio, did, {"acquisition": "random"})
    proposal = stream[-1][1]
    assert stream[-1][0] == "proposal" and proposal["acquisition"] == "random"
    assert proposal["environment_id"] != "env-0"
    # Without a posterior there are no draws to plan; the proposal still stands.
    assert studio.api("GET", f"/api/designs/{did}")["proposal"] == proposal


def test_participants_touch_only_their_own_designs(studio: Studio, service: RunningServer) -> None:
    theirs = create(studio)["id"]
    with ArdClient(service.address) as client:  # a session as the study routes make one for a participant
        mine = client.create_session(**{k: v for k, v in SMALL_DESIGN.items()}).session_id
    token = "participant-token-" + mine
    store = StudioStore(Path(studio.home) / "studio.sqlite")
    try:
        # A whole study's settings: the admin's study list (on the same studio) reads every study's.
        config = StudyConfig(name="api test " + mine, world="lavaland", acquisitions=("random",), rounds=1).to_json()
        store.add_study("api-test-" + mine, "api test " + mine, config, [("p-" + mine, token, ["random"])])
        store.add_design(mine, "p-" + mine)
    finally:
        store.close()
    assert studio.api("GET", "/api/caller", token=token) == {"role": "participant"}
    assert studio.api("GET", "/api/caller") == {"role": "admin"}
    assert studio.api("GET", f"/api/designs/{mine}", token=token)["id"] == mine
    plan = studio.api("POST", f"/api/designs/{mine}/plan", {"environment_ids": ["env-0"], "weights": BOLD}, token)
    assert len(plan["plans"]) == 1
    for method, path, body in (
        ("GET", f"/api/designs/{theirs}", None),
        ("POST", f"/api/designs/{theirs}/plan", {"environment_ids": ["env-0"], "weights": BOLD}),
        ("GET", f"/api/designs/{theirs}/scene?environment_id=env-0", None),
        ("GET", "/api/designs", None),
        ("POST", "/api/designs", SMALL_DESIGN),
        ("POST", f"/api/designs/{mine}/answers", {"environment_id": "env-0", "proxy": BOLD}),
    ):
        assert refused(studio, method, path, body, token).status == 403, (method, path)


def test_a_plan_never_waits_behind_another_designs_proposal(studio: Studio) -> None:
    # 32 scoring particles (SMALL_DESIGN's 8 would make the proposal too short to overlap the plan).
    slow, quick = create(studio, num_candidates=256, num_proposal_particles=32)["id"], create(studio)["id"]
    studio.api("POST", f"/api/designs/{slow}/answers", {"environment_id": "env-0", "proxy": BOLD})
    studio.api("POST", f"/api/designs/{quick}/plan", {"environment_ids": ["env-0"], "weights": BOLD})  # compiled
    seen: list[tuple[float, str]] = []

    def propose() -> None:  # max-info plans 256 candidates x 32 posterior particles
        for kind, _ in studio.events(f"/api/designs/{slow}/proposals", {"acquisition": "max_info"}):
            seen.append((time.monotonic(), kind))

    thread = threading.Thread(target=propose)
    thread.start()
    try:
        deadline = time.monotonic() + 120
        while not seen and time.monotonic() < deadline:
            time.sleep(0.01)
        assert seen and seen[0][1] == "progress", seen
        started = time.monotonic()
        studio.api("POST", f"/api/designs/{quick}/plan", {"environment_ids": ["env-0"], "weights": CAREFUL})
        planned = time.monotonic()
    finally:
        thread.join(timeout=300)
    finished = max(t for t, kind in seen if kind == "proposal")
    assert planned < finished, f"the plan took {planned - started:.2f} s and came after the proposal"


def test_a_design_survives_a_studio_restart(service: RunningServer, tmp_path: Path) -> None:
    args = ("--service", service.address, "--admin-token", "restart-token")
    first = start_studio(str(tmp_path), *args)
    try:
        did = first.api("POST", "/api/designs", SMALL_DESIGN)["id"]
        first.api("POST", f"/api/designs/{did}/answers", {"environment_id": "env-0", "proxy": BOLD})
        [(_, proposal)] = [e for e in first.events(f"/api/designs/{did}/proposals", {}) if e[0] == "proposal"]
        before = first.api("GET", f"/api/designs/{did}")
    finally:
        first.stop()
    second = start_studio(str(tmp_path), *args)
    try:
        after = second.api("GET", f"/api/designs/{did}")
    finally:
        second.stop()
    assert after == before and after["proposal"] == proposal and len(after["rounds"]) == 1


def test_without_a_service_the_studio_runs_its_own_and_stops_it(tmp_path: Path) -> None:
    first = start_studio(str(tmp_path), "--admin-token", "own-token")
    try:
        assert first.api("GET", "/api/health") == {"studio": "serving", "service": "serving"}
        did = first.api("POST", "/api/designs", SMALL_DESIGN)["id"]
        match = re.search(r"the service listens on 127\.0\.0\.1:(\d+)", first.log())
        assert match, first.log()
        service_port = int(match.group(1))
    finally:
        first.process.terminate()  # the studio alone: it must stop its service itself
        first.process.wait(timeout=60)
        first.stop()
    assert first.process.returncode == 0, first.log()
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", service_port), timeout=5).close()
    assert (tmp_path / "ard.sqlite").exists() and (tmp_path / "studio.sqlite").exists()
    second = start_studio(str(tmp_path), "--admin-token", "own-token")
    try:  # the sessions of its own service are kept in HOME/ard.sqlite
        assert second.api("GET", f"/api/designs/{did}")["world"] == "lavaland"
    finally:
        second.stop()


def test_request_bodies_need_a_length_within_the_limit(studio: Studio) -> None:
    headers = {"Authorization": f"Bearer {studio.admin_token}", "Content-Type": "application/json"}
    host, port = studio.base_url.removeprefix("http://").split(":")
    # A 1.3 MB body is refused on its declared length alone, before it is read: the studio answers
    # and closes, so the request's headers go out without the body (sending it would race the close).
    connection = http.client.HTTPConnection(host, int(port), timeout=30)
    try:
        connection.putrequest("POST", "/api/designs")
        for name, value in {**headers, "Content-Length": str(1_300_000)}.items():
            connection.putheader(name, value)
        connection.endheaders()
        response = connection.getresponse()
        assert response.status == 413 and "at most" in json.loads(response.read())["error"]["message"]
    finally:
        connection.close()
    connection = http.client.HTTPConnection(host, int(port), timeout=30)
    try:
        connection.request("POST", "/api/designs", body=iter([b'{"world": ', b'"lavaland"}']), headers=headers)
        response = connection.getresponse()  # http.client sends an iterable body chunked, without a length
        assert response.status == 411 and "Content-Length" in json.loads(response.read())["error"]["message"]
    finally:
        connection.close()


def test_leaving_a_proposal_cancels_it(studio: Studio) -> None:
    design = create(studio, num_candidates=256, num_proposal_particles=32)  # long enough to leave mid-way
    did = design["id"]
    studio.api("POST", f"/api/designs/{did}/answers", {"environment_id": "env-0", "proxy": BOLD})
    host, port = studio.base_url.removeprefix("http://").split(":")
    connection = http.client.HTTPConnection(host, int(port), timeout=120)
    headers = {"Authorization": f"Bearer {studio.admin_token}", "Content-Type": "application/json"}
    connection.request("POST", f"/api/designs/{did}/proposals", body=b'{"acquisition": "max_info"}', headers=headers)
    response = connection.getresponse()
    assert response.status == 200 and response.headers["content-type"].startswith("text/event-stream")
    while not response.readline().startswith(b"event: progress"):
        pass
    connection.close()  # the page went away after the first progress event
    # An answer waits for the session's lock, which the proposal holds until it ends: cancelled, it
    # ends without registering its environment or being recorded.
    state = studio.api("POST", f"/api/designs/{did}/answers", {"environment_id": "env-0", "proxy": CAREFUL})
    assert state["version"] == 2
    assert [e["id"] for e in state["environments"]] == [e["id"] for e in design["environments"]]
    assert state["proposal"] is None


def test_a_service_gone_is_503(tmp_path: Path) -> None:
    server = start_server(str(tmp_path / "ard.sqlite"), "--warm-up", "none")
    try:
        studio = start_studio(str(tmp_path / "home"), "--service", server.address, "--admin-token", "gone")
    finally:
        server.stop()
    try:
        error = refused(studio, "GET", "/api/worlds")
        assert error.status == 503 and error.body["error"]["message"], error.body
        assert studio.api("GET", "/api/health") == {"studio": "serving", "service": "not serving"}
    finally:
        studio.stop()
