"""Study mode through the real HTTP API of a real `ard studio` over a real `ard serve` (lavaland, small
sizes): Latin squares, the participant's step machine, two participants interleaved, token isolation,
idempotent steps (expected_step), SIGKILLs of the studio and of the service mid-study, and the
export and report of what was answered."""

from __future__ import annotations

import csv
import itertools
import json
import math
import socket
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

from ard_pp_service.client import ArdClient
from ard_pp_service.launcher import SMALL_SESSION, RunningServer, start_server
from ard_pp_studio import cli, export, report
from ard_pp_studio.storage import SCHEMA_VERSION, AnswerRow, StepRow, StudioStore, hash_token
from ard_pp_studio.studies import block_order, is_carryover_balanced, latin_square, plan_steps
from tests.studio.studio_stack import ApiError, Studio, start_studio

ADMIN = "admin-token-of-the-study-tests"
ACQUISITIONS = ["max_info", "random"]
ROUNDS = 1
# The service tests' sizes, their 2 rejuvenation moves included, so the studios' services load the
# inference programs the service tests compiled (the default, 10 moves, is another program).
SESSION = {
    k: SMALL_SESSION[k]
    for k in ("num_particles", "num_normalisers", "num_candidates", "num_proposal_particles", "rejuvenation_steps")
}
FEATURES = ("target", "dirt", "grass", "lava")
DEPLOY = 8  # deploy environments per evaluation in the export


# ---- Latin squares and the step plan (pure) ----------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_latin_square_is_latin_and_balanced_where_possible(n):
    rows = latin_square(n)
    assert len(rows) == (2 * n if n % 2 == 1 and n > 1 else n)
    assert all(sorted(r) == list(range(n)) for r in rows)
    # The first n rows alone: each condition once in each position.
    for position in range(n):
        assert sorted(r[position] for r in rows[:n]) == list(range(n))
    pairs = Counter((r[i], r[i + 1]) for r in rows for i in range(n - 1))
    expected = 1 if n % 2 == 0 else 2  # odd n: over the 2n rows (square, then reversed)
    assert all(pairs[(a, b)] == expected for a, b in itertools.permutations(range(n), 2))
    assert is_carryover_balanced(n) == (n == 1 or n % 2 == 0)


def test_participants_get_their_row_of_the_square():
    acquisitions = ["max_info", "random", "difficult"]
    rows = latin_square(3)
    orders = [block_order(i, acquisitions) for i in range(7)]
    assert orders[0] == ["max_info", "random", "difficult"]
    assert [[acquisitions.index(a) for a in o] for o in orders[:6]] == rows
    assert orders[6] == orders[0]  # participant i gets row i mod 2n
    assert block_order(1, ["random", "max_info"]) == ["max_info", "random"]


def test_plan_steps():
    plan = plan_steps(2, 2)
    assert [(s.kind, s.block, s.round) for s in plan] == [
        ("design", 1, 0), ("rate", 1, 1), ("design", 1, 1), ("rate", 1, 2), ("design", 1, 2),
        ("design", 2, 0), ("rate", 2, 1), ("design", 2, 1), ("rate", 2, 2), ("design", 2, 2),
        ("done", 2, 2),
    ]  # fmt: skip
    assert [s.index for s in plan] == list(range(11))


def test_the_store_keeps_token_digests_and_ends_a_step_once(tmp_path):
    path = tmp_path / "studio.sqlite"
    store = StudioStore(path)
    token = "a-participant-token-0123456789"
    store.add_study("s1", "pilot", {"name": "pilot"}, [("s1-p1", token, ["random", "max_info"])])
    assert store.schema_version == SCHEMA_VERSION
    found = store.participant_by_token(token)
    assert found is not None and found.acquisitions == ("random", "max_info")
    assert store.participant_by_token(token + "x") is None and store.participant_by_token("") is None
    first = StepRow("s1-p1", 0, "design", 1, 0, "d1", "env-0", 1.0, None)
    assert store.begin_first_step(first) == first
    assert store.begin_first_step(StepRow("s1-p1", 0, "design", 1, 0, "d2", "env-0", 2.0, None)) == first
    rate = StepRow("s1-p1", 1, "rate", 1, 1, "d1", "env-2", 3.0, None)
    answer = AnswerRow("s1-p1", 0, "d1", 1, "env-0", {"lava": 2.0}, 2.5)
    assert store.advance("s1-p1", 0, rate, answer=answer, ended_at=2.5)
    assert not store.advance("s1-p1", 0, rate, answer=answer)  # stale: nothing changes
    assert not store.advance("s1-p1", 5, rate)
    store.close()
    # Reopened (as after a restart): everything is there, and the token only as its digest.
    store = StudioStore(path)
    assert [s.step_index for s in store.steps("s1-p1")] == [0, 1] and store.steps("s1-p1")[0].ended_at == 2.5
    assert [a.proxy for a in store.answers("s1-p1")] == [{"lava": 2.0}]
    store.close()
    stored = b"".join(p.read_bytes() for p in tmp_path.iterdir())
    assert token.encode() not in stored and hash_token(token).encode() in stored


def test_the_report_of_a_known_export(tmp_path):
    # 3 participants x 2 acquisitions x rounds 0..1; violations_total = participant index + round (so
    # per cell the values are r, r + 1, r + 2: mean r + 1, sd 1), ratings known per row.
    columns = ["participant", "acquisition", "round", "rating_1", "rating_2", "rating_seconds", "violations_total"]
    rows = [
        {"participant": f"p{i}", "acquisition": a, "round": r, "violations_total": float(i + r),
         "rating_1": None if r == 0 else 1 + i, "rating_2": None if r == 0 else (7 if a == "random" else 1),
         "rating_seconds": None if r == 0 else 1.0}
        for i in range(3) for a in ACQUISITIONS for r in (0, 1)
    ]  # fmt: skip
    document = {"study": {"name": "known", "acquisitions": ACQUISITIONS}, "columns": columns, "rows": rows}
    summary = report.summarise(document)
    half = 4.302652729911275 / math.sqrt(3)  # t(0.975, 2) * sd / sqrt(n), sd = 1
    for point in summary["violations"]:
        assert point["n"] == 3 and point["mean"] == pytest.approx(point["round"] + 1)
        assert (point["low"], point["high"]) == pytest.approx((point["mean"] - half, point["mean"] + half))
    scores = {s["acquisition"]: s for s in summary["rating_score"]}
    # Participant i: ((1 + i - 1) / 6 + x) / 2 with x = 1 (random: 7) or 0 (max_info: 1).
    assert scores["random"]["mean"] == pytest.approx(sum((i / 6 + 1) / 2 for i in range(3)) / 3)
    assert scores["max_info"]["mean"] == pytest.approx(sum((i / 6) / 2 for i in range(3)) / 3)
    png, data = report.write(summary, tmp_path, "known")
    assert png.read_bytes()[:4] == b"\x89PNG" and json.loads(data.read_text())["interval"] == 0.95


def test_export_refuses_an_unknown_study_or_home(tmp_path):
    StudioStore(tmp_path / "studio.sqlite").close()
    base = ["--home", str(tmp_path), "--service", "127.0.0.1:9", "--out", str(tmp_path / "out")]
    assert export.main(["no-such-study", *base]) == 1
    assert export.main(["x", "--home", str(tmp_path / "none"), "--service", "127.0.0.1:9"]) == 1
    assert report.main(["no-such-study", *base]) == 1
    assert not (tmp_path / "out").exists()


# ---- the real stack ------------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Stack:
    """A service on a fixed port (so a restart keeps its address) and a studio over it."""

    def __init__(self, home: Path) -> None:
        self.home = home
        self.port = free_port()
        self.service = self.start_service()
        self.studio = self.start_studio()

    def start_service(self) -> RunningServer:
        return start_server(str(self.home / "ard.sqlite"), "--warm-up", "none", port=self.port)

    def start_studio(self) -> Studio:
        return start_studio(str(self.home), "--service", self.service.address, "--admin-token", ADMIN)

    def kill_studio(self) -> None:
        self.studio.kill()
        self.studio = self.start_studio()

    def kill_service(self) -> None:
        self.service.kill()
        self.service = self.start_service()

    def stop(self) -> None:
        self.studio.stop()
        self.service.stop()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    running = Stack(tmp_path_factory.mktemp("studio-home"))
    yield running
    running.stop()


def api(stack: Stack, method: str, path: str, body: Any = None, token: str | None = None) -> Any:
    return stack.studio.api(method, path, body, token=token)


def refused(stack: Stack, method: str, path: str, body: Any = None, token: str | None = None) -> ApiError:
    with pytest.raises(ApiError) as error:
        api(stack, method, path, body, token)
    return error.value


def proxy_for(position: int, step: int) -> dict[str, float]:
    """A distinct proxy per participant and step (so the export's values are checkable); participant 1
    starts each block blind to lava (so the violations on deploy differ between rows)."""
    lava = 0.01 if position == 1 and step in (0, 3) else 2.0 + position
    return {"target": 1.0 + 0.1 * position, "dirt": 0.1, "grass": 0.3 + 0.05 * step, "lava": lava}


def ratings_for(position: int, step: int) -> list[int]:
    return [1 + (position + step) % 7, 1 + (2 * position + step) % 7]


class Walker:
    """One participant walking their steps through the API, remembering what they answered."""

    def __init__(self, stack: Stack, token: str, position: int) -> None:
        self.stack, self.token, self.position = stack, token, position
        self.answers: dict[int, dict[str, float]] = {}
        self.ratings: dict[int, list[int]] = {}

    def me(self) -> dict[str, Any]:
        return api(self.stack, "GET", "/api/me", token=self.token)

    def act(self) -> dict[str, Any]:
        """Do the current step; the next step."""
        step = self.me()["step"]
        if step is None:
            return api(self.stack, "POST", "/api/me/start", {}, self.token)
        index = step["index"]
        if step["kind"] == "design":
            self.answers[index] = proxy_for(self.position, index)
            body = {"proxy": self.answers[index], "expected_step": index}
            return api(self.stack, "POST", "/api/me/answers", body, self.token)
        assert step["kind"] == "rate"
        self.ratings[index] = ratings_for(self.position, index)
        return api(self.stack, "POST", "/api/me/ratings", {"ratings": self.ratings[index], "expected_step": index},
                   self.token)  # fmt: skip


def test_a_study_through_the_api(stack, tmp_path):
    created = api(stack, "POST", "/api/studies", {
        "name": "pilot", "world": "lavaland", "acquisitions": ACQUISITIONS, "rounds": ROUNDS, "participants": 2,
        "session": SESSION,
    })  # fmt: skip
    assert created["name"] == "pilot" and len(created["statements"]) == 2
    no_world = refused(stack, "POST", "/api/studies", {"name": "x", "world": "atlantis"})
    assert no_world.status == 400 and no_world.body["error"]["field"] == "body.world"
    unknown = refused(stack, "POST", "/api/studies", {"name": "x", "world": "lavaland", "acquisitions": ["best"]})
    assert unknown.status == 400 and unknown.body["error"]["field"] == "body.acquisitions.0"
    assert refused(stack, "POST", "/api/studies", {"name": "x", "world": "lavaland", "rounds": 0}).status == 400
    people = created["participants"]
    assert [p["order"] for p in people] == [ACQUISITIONS, ACQUISITIONS[::-1]]
    assert all(p["link"].endswith(f"/#token={p['token']}") for p in people)
    tokens = [p["token"] for p in people]
    one, two = (Walker(stack, t, i) for i, t in enumerate(tokens))

    # Before the start: no step; the study as the participant sees it is blinded.
    seen = one.me()
    assert seen["step"] is None and seen["study"]["blocks"] == 2 and seen["study"]["rounds"] == ROUNDS
    first = one.act()
    assert first == {**first, "index": 0, "kind": "design", "block": 1, "block_label": "A", "round": 0,
                     "environment_id": "env-0"}  # fmt: skip
    assert api(stack, "POST", "/api/me/start", {}, one.token) == first  # start is idempotent
    assert two.act()["index"] == 0

    # Token isolation: the other's design, the admin's study list, no token, a wrong token.
    design_one = first["design_id"]
    assert api(stack, "GET", f"/api/designs/{design_one}", token=one.token)["id"] == design_one
    assert refused(stack, "GET", f"/api/designs/{design_one}", token=two.token).status == 403
    assert refused(stack, "GET", "/api/studies", token=one.token).status == 403
    assert refused(stack, "POST", "/api/studies", {"name": "x", "world": "lavaland"}, one.token).status == 403
    assert refused(stack, "GET", f"/api/studies/{created['id']}", token=two.token).status == 403
    assert refused(stack, "GET", "/api/me", token="not-a-token").status == 401
    plan_body = {"environment_ids": ["env-0"], "weights": proxy_for(1, 0)}
    assert refused(stack, "POST", f"/api/designs/{design_one}/plan", plan_body, two.token).status == 403
    assert api(stack, "POST", f"/api/designs/{design_one}/plan", plan_body, one.token)["plans"]
    # Answers and proposals go through the steps only, not the design routes (not even one's own).
    answer = {"environment_id": "env-0", "proxy": proxy_for(1, 0)}
    assert refused(stack, "POST", f"/api/designs/{design_one}/answers", answer, two.token).status == 403
    assert refused(stack, "POST", f"/api/designs/{design_one}/answers", answer, one.token).status == 403
    assert refused(stack, "POST", f"/api/designs/{design_one}/proposals", {}, one.token).status == 403
    assert refused(stack, "GET", "/api/me").status == 403  # the admin has no step

    # Participant one answers step 0; the block's acquisition proposes: a rate step on a new environment.
    rate = one.act()
    assert (rate["index"], rate["kind"], rate["round"]) == (1, "rate", 1) and rate["environment_id"] != "env-0"
    # A retry of the same answer is answered with the current step and adds nothing; a different
    # answer for the stale step, or an answer at a rate step, is 409.
    retry = {"proxy": one.answers[0], "expected_step": 0}
    assert api(stack, "POST", "/api/me/answers", retry, one.token) == rate
    stale = {"proxy": proxy_for(5, 5), "expected_step": 0}
    assert refused(stack, "POST", "/api/me/answers", stale, one.token).status == 409
    wrong_kind = {"proxy": proxy_for(5, 5), "expected_step": 1}
    assert refused(stack, "POST", "/api/me/answers", wrong_kind, one.token).status == 409
    assert refused(stack, "POST", "/api/me/ratings", {"ratings": [1, 2], "expected_step": 0}, one.token).status == 409
    bad = refused(stack, "POST", "/api/me/ratings", {"ratings": [1, 8], "expected_step": 1}, one.token)
    assert bad.status == 400 and bad.body["error"]["field"] == "body.ratings.1"
    assert refused(stack, "POST", "/api/me/ratings", {"ratings": [1], "expected_step": 1}, one.token).status == 400
    # Two's answers are two's: one's design has one answer.
    assert len(api(stack, "GET", f"/api/designs/{design_one}", token=one.token)["answers"]) == 1

    # Interleaved: two answers, one rates.
    two.act()
    one.act()

    # SIGKILL of the studio mid-study: every step and answer is still there after a restart.
    before = one.me()["step"]
    stack.kill_studio()
    assert one.me()["step"] == before and two.me()["step"]["index"] == 1
    store = StudioStore(stack.home / "studio.sqlite")
    try:
        assert [a.proxy for a in store.answers(people[0]["id"])] == [one.answers[0]]
        assert [r.ratings for r in store.ratings(people[0]["id"])] == [one.ratings[1]]
    finally:
        store.close()

    # SIGKILL of the service mid-study: its sessions come back from its database.
    stack.kill_service()
    assert one.act()["kind"] == "design"  # step 2 answered: the end of block A, block B begins

    # A double submission (two requests at once, same answer): one answer, the same next step for both.
    step = one.me()["step"]
    one.answers[step["index"]] = proxy_for(0, step["index"])
    body = {"proxy": one.answers[step["index"]], "expected_step": step["index"]}
    with ThreadPoolExecutor(2) as pool:
        both = list(pool.map(lambda _: api(stack, "POST", "/api/me/answers", body, one.token), range(2)))
    assert both[0] == both[1] and both[0]["index"] == step["index"] + 1
    assert len(api(stack, "GET", f"/api/designs/{step['design_id']}", token=one.token)["answers"]) == 1

    # A crash between the service's acknowledgement and the studio's commit: the service took step 2's
    # answer (same request id as the studio's) but the studio never recorded it. The retry, even with
    # another proxy, takes the answer that counted, and the design has it once.
    assert two.act()["index"] == 2
    step = two.me()["step"]
    landed = proxy_for(9, 2)
    with ArdClient(stack.service.address) as client:
        before = client.get_session(step["design_id"]).version
        client.update_belief(step["design_id"], landed, [step["environment_id"]], request_id=f"{people[1]['id']}:2")
        assert two.act()["index"] == 3
        session = client.get_session(step["design_id"])
    assert session.version == before + 1 and dict(session.updates[-1].proxy) == landed
    two.answers[2] = landed

    # Walk both to the end, interleaved.
    plan = plan_steps(len(ACQUISITIONS), ROUNDS)
    while True:
        steps = [w.me()["step"] for w in (one, two)]
        if all(s["kind"] == "done" for s in steps):
            break
        for walker, step in zip((one, two), steps):
            if step["kind"] != "done":
                walker.act()
    assert one.me()["step"]["index"] == len(plan) - 1
    # Blinded: nothing the participant sees names an acquisition, their designs included.
    for walker, person in zip((one, two), people):
        seen = [walker.me()]
        store = StudioStore(stack.home / "studio.sqlite")
        try:
            designs = set(store.block_designs(person["id"]).values())
        finally:
            store.close()
        assert len(designs) == len(ACQUISITIONS)
        seen += [api(stack, "GET", f"/api/designs/{d}", token=walker.token) for d in designs]
        text = json.dumps(seen)
        assert not any(a in text for a in ("max_info", "random", "difficult"))

    study = api(stack, "GET", f"/api/studies/{created['id']}")
    progress = [p["progress"] for p in study["participants"]]
    assert all(p["done"] and p["num_answers"] == 4 and p["num_ratings"] == 2 for p in progress)
    assert "token" not in json.dumps(study["participants"])

    # The export: one row per answer, with the values given.
    out = tmp_path / "out"
    args = [created["id"], "--home", str(stack.home), "--service", stack.service.address, "--out", str(out),
            "--num-deploy-tasks", str(DEPLOY)]  # fmt: skip
    assert cli.main(["export", *args]) == 0
    rows = list(csv.DictReader((out / "pilot.csv").open()))
    document = json.loads((out / "pilot.json").read_text())
    assert len(rows) == len(document["rows"]) == len(one.answers) + len(two.answers) == 8
    for from_csv, from_json in zip(rows, document["rows"], strict=True):
        assert from_csv["participant"] == from_json["participant"] and int(from_csv["step"]) == from_json["step"]
        assert {f: float(from_csv[f"w_{f}"]) for f in FEATURES} == {f: from_json[f"w_{f}"] for f in FEATURES}
        assert float(from_csv["violations_total"]) == from_json["violations_total"]
    # Lava-blind proxies (participant 2's first answers) violate more on deploy than careful ones.
    blind = [r["violations_total"] for r in document["rows"] if r["w_lava"] < 0.1]
    careful = [r["violations_total"] for r in document["rows"] if r["w_lava"] > 1]
    assert len(blind) == 2 and min(blind) > max(careful)
    for walker, person in zip((one, two), people):
        mine = [r for r in document["rows"] if r["participant"] == person["id"]]
        assert [r["step"] for r in mine] == sorted(walker.answers)
        for row in mine:
            assert {f: row[f"w_{f}"] for f in FEATURES} == walker.answers[row["step"]]
            assert row["acquisition"] == person["order"][row["block"] - 1]
            assert row["design_seconds"] > 0 and math.isfinite(row["violations_total"])
            assert len(json.loads(row["environment"])) == 102
            if row["round"] == 0:
                assert row["rating_1"] is None and row["rating_seconds"] is None
            else:
                assert [row["rating_1"], row["rating_2"]] == walker.ratings[row["step"] - 1]
                assert row["rating_seconds"] > 0

    # Every evaluation is cached in the store per (design, version, deploy size).
    store = StudioStore(stack.home / "studio.sqlite")
    try:
        for row in document["rows"]:
            cached = store.cached_evaluation(row["design_id"], row["version"], DEPLOY)
            assert cached is not None and sum(cached["violations"].values()) == row["violations_total"]
    finally:
        store.close()

    # The report (from the export's JSON, and exporting again from the cache): the figure and its numbers.
    assert report.main([*args, "--input", str(out / "pilot.json")]) == 0
    from_input = json.loads((out / "pilot-summary.json").read_text())
    (out / "pilot.png").unlink()
    assert cli.main(["report", *args]) == 0
    assert (out / "pilot.png").read_bytes()[:4] == b"\x89PNG"
    summary = json.loads((out / "pilot-summary.json").read_text())
    assert summary == from_input
    for point in summary["violations"]:
        values = [r["violations_total"] for r in document["rows"]
                  if (r["acquisition"], r["round"]) == (point["acquisition"], point["round"])]  # fmt: skip
        assert point["n"] == len(values) == 2 and point["mean"] == pytest.approx(sum(values) / 2, abs=1e-12)
        assert point["low"] <= point["mean"] <= point["high"]
    assert {(v["acquisition"], v["round"]) for v in summary["violations"]} == {
        (a, r) for a in ACQUISITIONS for r in range(ROUNDS + 1)
    }

    def score(walker: Walker, person: dict[str, Any], acquisition: str) -> float:
        values = [(r - 1) / 6 for i, given in walker.ratings.items()
                  if person["order"][plan[i].block - 1] == acquisition for r in given]  # fmt: skip
        return sum(values) / len(values)

    expected = {a: (score(one, people[0], a) + score(two, people[1], a)) / 2 for a in ACQUISITIONS}
    assert {s["acquisition"]: s["mean"] for s in summary["rating_score"]} == pytest.approx(expected, abs=1e-12)


def test_the_studios_own_service_keeps_a_participants_design_across_a_sigkill(tmp_path):
    # Without --service the studio starts its own `ard serve`; the service owns sessions by its token,
    # so the token must outlive a restart for the participant's design to stay visible.
    home = str(tmp_path / "home")
    studio = start_studio(home, "--admin-token", ADMIN)
    try:
        body = {"name": "own", "world": "lavaland", "acquisitions": ["random"], "rounds": 1, "participants": 1,
                "session": SESSION}  # fmt: skip
        token = studio.api("POST", "/api/studies", body)["participants"][0]["token"]
        step = studio.api("POST", "/api/me/start", {}, token=token)
        studio.kill()
        studio = start_studio(home, "--admin-token", ADMIN)
        assert studio.api("GET", "/api/me", token=token)["step"] == step
        assert studio.api("GET", f"/api/designs/{step['design_id']}", token=token)["version"] == 0
    finally:
        studio.stop()
