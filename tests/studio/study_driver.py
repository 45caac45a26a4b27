"""Participants of a study driven through the page (the DOM contract), several at once.

Each participant has a browser context of their own and is a small state machine: `act` does the
current step's work on the page (moves sliders and submits, or rates) without waiting for the
studio's answer; `settle` waits until the step has advanced. Acting for everyone before settling
anyone makes the slow parts (an answer, then the next proposal) overlap across participants.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from playwright.sync_api import BrowserContext, Page, Request, Response

from tests.studio.page_helpers import (
    current_redraw,
    open_studio,
    slider,
    slider_features,
    wait_idle,
    wait_next_redraw,
)
from tests.studio.studio_stack import Studio

STEP_SECONDS = 180.0  # the longest step: an answer, then the next proposal, on a busy machine


@dataclass
class Submitted:
    """What a participant sent at one step (the proxy read off the page, or the ratings)."""

    index: int
    kind: str
    block_label: str
    round: int
    environment_id: str
    proxy: dict[str, float] = field(default_factory=dict)
    ratings: list[int] = field(default_factory=list)


@dataclass
class PageParticipant:
    """One participant: their token, page and what they submitted."""

    studio: Studio
    token: str
    context: BrowserContext
    position: int
    page: Page = field(init=False)
    submitted: list[Submitted] = field(default_factory=list)
    acting_on: int | None = None
    moves: int = 0

    sent: list[tuple[str, Any]] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.page = self.context.new_page()
        self.watch_requests()

    def open(self) -> None:
        """Open the participant's link (the page starts the study when it has not begun) and wait
        until it shows the current step."""
        open_studio(self.page, self.studio.base_url, self.token, timeout_ms=STEP_SECONDS * 1000)
        step = self.step()
        if step is None:
            deadline = time.monotonic() + STEP_SECONDS
            while (step := self.step()) is None:
                if time.monotonic() > deadline:
                    raise AssertionError(f"participant {self.position} could not start")
                time.sleep(0.2)
        self.wait_shown(step)

    def watch_requests(self) -> None:
        """Keep what the page sends as answers and ratings (`sent`), and the API requests it saw
        refused or fail (`failures`)."""

        def sent(request: Request) -> None:
            if request.method == "POST" and request.url.endswith(("/api/me/answers", "/api/me/ratings")):
                self.sent.append((request.url.rsplit("/", 1)[1], request.post_data_json))

        def answered(response: Response) -> None:
            if "/api/" in response.url and response.status >= 400:
                self.failures.append(f"{response.status} {response.request.method} {response.url}")

        self.page.on("request", sent)
        self.page.on("response", answered)
        self.page.on("requestfailed", lambda r: self.failures.append(f"failed {r.method} {r.url}: {r.failure}"))

    def me(self) -> dict[str, Any]:
        answer: dict[str, Any] = self.studio.api("GET", "/api/me", token=self.token)
        return answer

    def step(self) -> dict[str, Any] | None:
        """The current step (None before the participant starts)."""
        step: dict[str, Any] | None = self.me()["step"]
        return step

    def wait_shown(self, step: dict[str, Any] | None) -> None:
        """Wait until the page shows `step` (its kind on `body[data-step]` and its block and round in
        the title), then until it is idle."""
        timeout = STEP_SECONDS * 1000
        self.page.wait_for_selector('body[data-view="participant"]', state="attached", timeout=timeout)
        if step is None:
            return
        if step["kind"] == "done":
            self.page.wait_for_selector('body[data-step="done"] #done', state="attached", timeout=timeout)
        else:
            title = f"Block {step['block_label']} of "
            self.page.wait_for_function(
                """([kind, title, round]) => {
                    const main = document.getElementById('main');
                    return main && document.body.dataset.step === kind && main.textContent.includes(title)
                        && main.textContent.includes(`round ${round} of`);
                }""",
                arg=[step["kind"], title, step["round"]],
                timeout=timeout,
            )
        wait_idle(self.page, timeout)

    def done(self) -> bool:
        step = self.step()
        return step is not None and bool(step["kind"] == "done")

    def proxy_on_page(self) -> dict[str, float]:
        """The weights the page shows (its sliders are log weights)."""
        values = self.page.eval_on_selector_all(
            "input[type=range][data-feature]", "xs => xs.map(x => [x.getAttribute('data-feature'), x.value])"
        )
        return {str(name): math.exp(float(value)) for name, value in values}

    def act(self, slider_moves: int = 2, rating: int | None = None) -> Submitted:
        """Do the current step on the page and send it (without waiting for the answer)."""
        step = self.step()
        assert step is not None, "open() starts the study"
        kind = step["kind"]
        self.wait_shown(step)
        record = Submitted(step["index"], kind, step["block_label"], step["round"], step["environment_id"])
        if kind == "design":
            self.page.wait_for_selector("path#trajectory[data-drawn-at]", state="attached", timeout=STEP_SECONDS * 1000)
            features = slider_features(self.page)
            for i in range(slider_moves):
                feature = features[(self.position + self.moves + i) % len(features)]
                key = "ArrowRight" if (self.position + i) % 2 == 0 else "ArrowLeft"
                before = current_redraw(self.page)
                self.page.locator(slider(feature)).press(key)
                wait_next_redraw(self.page, before, STEP_SECONDS * 1000)
            self.moves += slider_moves
            record.proxy = self.proxy_on_page()
            self.page.click("button#submit")
        elif kind == "rate":
            statements = len(self.me()["study"]["statements"])
            for i in range(statements):
                # Varied by participant, block and round, so each acquisition gets its own mean.
                value = (
                    rating if rating is not None else 1 + (self.position + 2 * step["block"] + step["round"] + i) % 7
                )
                self.page.check(f'input[type=radio][name="rating-{i}"][value="{value}"]')
                record.ratings.append(value)
            self.page.click("button#submit-rating")
        else:
            raise AssertionError(f"nothing to do at a {kind!r} step")
        self.submitted.append(record)
        self.acting_on = step["index"]
        return record

    def settle(self, timeout_s: float = STEP_SECONDS) -> dict[str, Any]:
        """Wait until the step acted on has advanced (the studio's truth), then until the page is idle."""
        assert self.acting_on is not None
        deadline = time.monotonic() + timeout_s
        while True:
            step = self.step()
            assert step is not None
            if step["index"] > self.acting_on:
                break
            if time.monotonic() > deadline:
                raise AssertionError(f"participant {self.position} stuck at step {step}: {self.page.content()[:2000]}")
            time.sleep(0.2)
        self.acting_on = None
        self.wait_shown(step)
        return step


def run_participants(participants: list[PageParticipant], rating: int | None = None) -> None:
    """Drive everyone to the end of the study, all acting before any settles at each step."""
    for p in participants:
        p.open()
    while True:
        active = [p for p in participants if not p.done()]
        if not active:
            return
        for p in active:
            p.act(rating=rating)
        for p in active:
            p.settle()
