"""A whole simulated study through the page: 3 participants x 3 acquisitions x 3 rounds on Lavaland
(small inference sizes), everyone in their own browser context at once, moving sliders, submitting
and rating; then `ard studio export` (every answer the pages sent is a row, with its proxy and the
ratings before it) and `ard studio report` (its rating scores are the ones the pages sent).

    .venv/bin/python -m pytest tests/studio/test_full_study.py -m slow
    .venv/bin/python -m tests.studio.test_full_study [--out DIR]   # the same, keeping its files
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import Browser, sync_playwright

from .browser_fixtures import VIEWPORT, launch_chromium
from .studio_stack import start_studio
from .study_driver import PageParticipant, run_participants
from .test_study_page import check_export, create_study, export

logger = logging.getLogger(__name__)
PARTICIPANTS, ACQUISITIONS, ROUNDS = 3, ["max_info", "random", "difficult"], 3


def expected_rating_scores(study: dict[str, Any], people: list[PageParticipant]) -> dict[str, float]:
    """The report's rating score per acquisition from what the pages sent: each rating r as
    (r - 1) / 6, averaged per participant and acquisition, then over participants."""
    per: dict[str, list[float]] = defaultdict(list)
    orders = {p["position"]: p["order"] for p in study["participants"]}
    for person in people:
        blocks = {s.index: s.block_label for s in person.submitted}
        mine: dict[str, list[float]] = defaultdict(list)
        for kind, body in person.sent:
            if kind != "ratings":
                continue
            acquisition = orders[person.position][ord(blocks[body["expected_step"]]) - ord("A")]
            mine[acquisition] += [(r - 1) / 6 for r in body["ratings"]]
        for acquisition, values in mine.items():
            per[acquisition].append(sum(values) / len(values))
    return {a: sum(v) / len(v) for a, v in per.items()}


def run_full_study(browser: Browser, work: Path) -> dict[str, Any]:
    """Run the study in a fresh studio over `work`/home, then export and report into `work`;
    returns {"seconds", "rows", "report"}."""
    started = time.monotonic()
    studio = start_studio(str(work / "home"))
    contexts = []
    try:
        study = create_study(studio, "full-study", PARTICIPANTS, ACQUISITIONS, ROUNDS)
        contexts = [browser.new_context(viewport=VIEWPORT) for _ in study["participants"]]
        people = [
            PageParticipant(studio, p["token"], context, p["position"])
            for p, context in zip(study["participants"], contexts)
        ]
        run_participants(people)
        for person in people:
            assert person.failures == [], person.failures
            assert person.done()
    finally:
        for context in contexts:
            context.close()
        studio.stop()
    studied_s = time.monotonic() - started
    # Afterwards, as a person would: the studio is stopped, export and report start the service.
    document = export(studio.home, study["id"], work / "export")
    check_export(document, study, people)
    out = work / "report"
    args = [sys.executable, "-m", "ard_pp.cli", "studio", "report", study["id"], "--home", studio.home]
    args += ["--out", str(out), "--input", str(next((work / "export").glob("*.json")))]
    done = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert len(list(out.glob("*.png"))) == 1
    report = json.loads(next(out.glob("*-summary.json")).read_text())
    scores = {row["acquisition"]: row for row in report["rating_score"]}
    expected_scores = expected_rating_scores(study, people)
    # The ratings differ by block, so a score reported under another acquisition would be caught.
    assert len({round(v, 9) for v in expected_scores.values()}) == len(ACQUISITIONS)
    for acquisition, expected in expected_scores.items():
        assert scores[acquisition]["n"] == PARTICIPANTS
        assert math.isclose(scores[acquisition]["mean"], expected, rel_tol=1e-9), (acquisition, scores, expected)
    cells = {(row["acquisition"], row["round"]): row["n"] for row in report["violations"]}
    assert cells == {(a, r): PARTICIPANTS for a in ACQUISITIONS for r in range(ROUNDS + 1)}
    return {"seconds_study": round(studied_s, 1), "rows": len(document["rows"]), "report": report}


@pytest.mark.slow
def test_a_full_study_through_the_page_is_exported_and_reported(browser: Browser, tmp_path: Path) -> None:
    result = run_full_study(browser, tmp_path)
    assert result["rows"] == PARTICIPANTS * len(ACQUISITIONS) * (ROUNDS + 1)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", default=None, help="keep the home, export and report here (default: a temporary folder)"
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    with tempfile.TemporaryDirectory(prefix="ard-full-study-") as folder, sync_playwright() as playwright:
        work = Path(args.out or folder)
        work.mkdir(parents=True, exist_ok=True)
        browser = launch_chromium(playwright)
        try:
            result = run_full_study(browser, work)
        finally:
            browser.close()
    logger.info("%d rows; the study took %.0f s through the page", result["rows"], result["seconds_study"])
    logger.info("rating scores: %s", json.dumps(result["report"]["rating_score"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
