"""A study through the page: two participants in two browser contexts at once (two acquisitions,
one round each), who move sliders, submit and rate; then `ard studio export` has every answer the
pages sent, with the ratings given before it, and nothing else. And (slow) a participant who goes on
in the same browser after the studio and its service are SIGKILLed mid-answer and between steps."""

from __future__ import annotations

import json
import math
import secrets
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from ard_pp_service.launcher import RunningServer

from .browser_fixtures import NewContext
from .conftest import SMALL_DESIGN
from .studio_stack import Studio, start_studio
from .study_driver import PageParticipant, run_participants

STUDY_SESSION = {k: v for k, v in SMALL_DESIGN.items() if k != "world"}


def create_study(studio: Studio, name: str, participants: int, acquisitions: list[str], rounds: int) -> dict[str, Any]:
    study: dict[str, Any] = studio.api(
        "POST",
        "/api/studies",
        {
            "name": name,
            "world": "lavaland",
            "acquisitions": acquisitions,
            "rounds": rounds,
            "participants": participants,
            "session": STUDY_SESSION,
        },
    )
    return study


def export(home: str, study: str, out: Path, *service: str) -> dict[str, Any]:
    """`ard studio export STUDY` (through the CLI, as a person runs it); the export's JSON."""
    args = [sys.executable, "-m", "ard_pp.cli", "studio", "export", study, "--home", home, "--out", str(out)]
    args += [*service, "--num-deploy-tasks", "3"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    files = sorted(out.glob("*.json"))
    assert len(files) == 1 and files[0].with_suffix(".csv").exists(), [p.name for p in out.iterdir()]
    document: dict[str, Any] = json.loads(files[0].read_text())
    return document


def check_export(document: dict[str, Any], study: dict[str, Any], people: list[PageParticipant]) -> None:
    """Every answer a page sent is one row of the export, with its proxy, and the ratings the page
    sent at the rate step before it (none in round 0); no other rows."""
    rows = document["rows"]
    blocks, rounds = len(study["acquisitions"]), study["rounds"]
    assert len(rows) == len(people) * blocks * (rounds + 1)
    ids = {p["position"]: p["id"] for p in study["participants"]}
    orders = {p["position"]: p["order"] for p in study["participants"]}
    for person in people:
        mine = sorted((r for r in rows if r["participant"] == ids[person.position]), key=lambda r: r["step"])
        answers = [body for kind, body in person.sent if kind == "answers"]
        ratings = [body for kind, body in person.sent if kind == "ratings"]
        assert [r["step"] for r in mine] == [body["expected_step"] for body in answers]
        for row, body in zip(mine, answers):
            for feature, weight in body["proxy"].items():
                assert math.isclose(row[f"w_{feature}"], weight, rel_tol=1e-9), (feature, row, body)
            assert row["acquisition"] == orders[person.position][row["block"] - 1]
            rated = [b["ratings"] for b in ratings if b["expected_step"] == row["step"] - 1]
            names = sorted(k for k in row if k.startswith("rating_") and k != "rating_seconds")
            if row["round"] == 0:
                assert rated == [] and all(row[n] is None for n in names)
            else:
                assert [[row[n] for n in names]] == rated
            assert row["violations_total"] is not None and row["design_seconds"] > 0
        # What the page sent is what the studio kept: every submitted step is in the export.
        assert [s.index for s in person.submitted if s.kind == "design"] == [r["step"] for r in mine]


def test_two_participants_at_once_rate_and_every_answer_is_exported(
    studio: Studio, service: RunningServer, new_context: NewContext, tmp_path: Path
) -> None:
    study = create_study(studio, "page-two", participants=2, acquisitions=["max_info", "random"], rounds=1)
    people = [PageParticipant(studio, p["token"], new_context(), p["position"]) for p in study["participants"]]
    run_participants(people)
    for person in people:
        assert person.failures == [], person.failures
        assert person.step() is not None and person.done()
        assert person.page.locator("#main #done").is_visible()
    progress = studio.api("GET", f"/api/studies/{study['id']}")
    assert all(p["progress"]["done"] for p in progress["participants"])
    document = export(studio.home, study["id"], tmp_path, "--service", service.address)
    check_export(document, study, people)


@pytest.mark.parametrize("token", ["", "not-a-token"])
def test_a_participant_page_without_a_valid_token_shows_why(
    studio: Studio, new_context: NewContext, token: str
) -> None:
    page = new_context().new_page()
    page.goto(f"{studio.base_url}/#token={token}" if token else studio.base_url + "/")
    page.wait_for_selector("#message[role=alert]:not(:empty)", timeout=30_000)
    assert "token" in (page.text_content("#message[role=alert]") or "").lower()


def restart(studio: Studio, admin_token: str) -> Studio:
    """SIGKILL the studio and its own service (nothing flushed or closed), then start both again on
    the same home and port (the page's address)."""
    port = int(studio.base_url.rsplit(":", 1)[1])
    studio.kill()
    return start_studio(studio.home, f"--admin-token={admin_token}", port=port)


# Slow (`make test-slow`; ~45 CPU s: two studio and service restarts under a browser). The fast suite
# covers its parts: test_studies.py's API-driven SIGKILLs of the studio, of the service and of the
# studio's own service (steps, answers and designs survive; a retried answer counts once),
# test_page.py's reload keeping the step and its refused requests shown in the alert line, and
# test_api.py's 503 while the service is gone.
@pytest.mark.slow
def test_a_participant_continues_in_the_browser_after_the_studio_and_its_service_are_killed(
    new_context: NewContext, tmp_path: Path
) -> None:
    admin_token = secrets.token_urlsafe(16)
    studio = start_studio(str(tmp_path / "home"), f"--admin-token={admin_token}")  # "=": a token may start with "-"
    try:
        study = create_study(studio, "restart", participants=1, acquisitions=["max_info"], rounds=1)
        person = PageParticipant(studio, study["participants"][0]["token"], new_context(), 0)
        person.open()
        # Killed while the first answer is on its way (the answer, then the proposal): the page
        # says the studio cannot be reached; the same page submits again once it is back.
        first = person.act()
        person.page.wait_for_selector("body[data-busy]", state="attached", timeout=10_000)
        studio = person.studio = restart(studio, admin_token)
        person.page.wait_for_selector("#message[role=alert]:not(:empty)", timeout=30_000)
        step = person.step()
        assert step is not None and step["index"] in (first.index, first.index + 1)
        if step["index"] == first.index:
            person.acting_on = None
            person.page.click("button#submit")
            person.acting_on = first.index
        person.settle()
        # Killed between steps: a reload of the page shows the step the participant was at.
        at = person.step()
        assert at is not None and at["kind"] == "rate"
        studio = person.studio = restart(studio, admin_token)
        person.page.reload()
        person.wait_shown(at)
        assert person.step() == at
        while not person.done():
            person.act()
            person.settle()
        lost = [f for f in person.failures if "/api/me/answers" not in f]
        assert lost == [], person.failures
    finally:
        studio.stop()
    document = export(studio.home, study["id"], tmp_path / "export")
    rows = document["rows"]
    assert [r["step"] for r in rows] == [0, 2] and [r["round"] for r in rows] == [0, 1]
    sent = [body for kind, body in person.sent if kind == "answers"]
    for row in rows:
        body = next(b for b in sent if b["expected_step"] == row["step"])
        assert all(math.isclose(row[f"w_{f}"], w, rel_tol=1e-9) for f, w in body["proxy"].items())
    ratings = [body["ratings"] for kind, body in person.sent if kind == "ratings"]
    assert [rows[1][n] for n in ("rating_1", "rating_2")] == ratings[-1]
