"""The page with a world it cannot trust, in the system's Chromium: a plug-in world (tests/studio/
hostile_world) whose feature, violation, world and scene texts are HTML/script payloads, registered
through a real entry point for a service of this module's own. Every payload shows as text, none
becomes markup, nothing runs; the same world without a scene is shown as the service's PNG.
"""

from __future__ import annotations

import base64
import json
import math
import os
import secrets
import urllib.parse
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from playwright.sync_api import ConsoleMessage, Dialog, Locator, Page

from ard_pp_service.launcher import RunningServer, start_server
from tests.temporary_worlds import register_worlds

from .browser_fixtures import NewContext
from .hostile_world import (
    HOSTILE_ALL,
    HOSTILE_FEATURES,
    HOSTILE_PICTURE_WORLD,
    HOSTILE_VIOLATIONS,
    HOSTILE_WORLD,
    SCENE_TEXT,
    START_LABEL,
)
from .page_helpers import current_redraw, open_studio, wait_drawn, wait_idle, wait_next_redraw
from .studio_stack import Studio, start_studio

ROOT = str(Path(__file__).resolve().parents[2])
PROPOSAL_MS = 300_000  # a first proposal compiles the world's acquisition (slow on a busy machine)
SIZES = {"num_particles": 200, "num_normalisers": 60, "num_candidates": 4, "num_proposal_particles": 8, "seed": 5}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DIRT = HOSTILE_FEATURES["dirt"]  # its highest weight sends env-0's walk another way
# Elements no payload may become, and any attribute naming an event handler.
INJECTED = """() => {
    const tags = [...document.querySelectorAll('img, iframe, b, style, script:not([src]), svg svg, object, embed')];
    const handlers = [...document.querySelectorAll('*')].filter(e => [...e.attributes].some(a => /^on/i.test(a.name)));
    return [...tags, ...handlers].map(e => e.outerHTML.slice(0, 120));
}"""


@dataclass
class Watch:
    """What a page did that it must not: dialogs, uncaught errors, console errors, refused requests."""

    dialogs: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    console: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)

    def attach(self, page: Page) -> None:
        def dialog(d: Dialog) -> None:
            self.dialogs.append(d.message)
            d.dismiss()

        def console(message: ConsoleMessage) -> None:
            if message.type == "error":
                self.console.append(message.text)

        page.on("dialog", dialog)
        page.on("pageerror", lambda error: self.errors.append(str(error)))
        page.on("console", console)
        page.on(
            "response",
            lambda r: self.refused.append(f"{r.status} {r.request.method} {r.url}") if r.status >= 400 else None,
        )

    def assert_clean(self) -> None:
        assert not self.console, self
        assert self.dialogs == [] and self.errors == [] and self.refused == [], self


@pytest.fixture(scope="module")
def hostile_studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    """`ard serve` with the hostile worlds on its PYTHONPATH (a dist-info folder, nothing
    installed), and `ard studio` over it."""
    folder = tmp_path_factory.mktemp("untrusted-world")
    plugins = register_worlds(
        folder / "plugins",
        {
            HOSTILE_WORLD: "tests.studio.hostile_world:HostileLavalandWorld",
            HOSTILE_PICTURE_WORLD: "tests.studio.hostile_world:HostilePictureWorld",
        },
        distribution="ard-pp-hostile-worlds",
    )
    path = os.pathsep.join(p for p in (str(plugins), ROOT, os.environ.get("PYTHONPATH")) if p)
    service: RunningServer = start_server(
        str(folder / "ard.sqlite"), "--warm-up", "none", env={**os.environ, "PYTHONPATH": path}
    )
    try:
        token = secrets.token_urlsafe(16)
        studio = start_studio(str(folder / "home"), "--service", service.address, f"--admin-token={token}")
        try:
            yield studio
        finally:
            studio.stop()
    finally:
        service.stop()


def weight_slider(page: Page, feature: str) -> Locator:
    """A feature's slider by its accessible name (a CSS selector would need the name escaped)."""
    return page.get_by_role("slider", name=f"weight of {feature}", exact=True)


def texts(page: Page, selector: str) -> list[str]:
    return [str(t) for t in page.eval_on_selector_all(selector, "xs => xs.map(x => x.textContent)")]


def page_weights(page: Page) -> dict[str, float]:
    values = page.eval_on_selector_all(
        "input[type=range][data-feature]", "xs => xs.map(x => [x.getAttribute('data-feature'), +x.value])"
    )
    return {str(name): math.exp(value) for name, value in values}


def png_of(studio: Studio, design_id: str, environment_id: str, weights: dict[str, float]) -> bytes:
    """The studio's `/png` answer (Render) for these weights."""
    query = urllib.parse.urlencode({"environment_id": environment_id, "weights": json.dumps(weights)})
    request = urllib.request.Request(
        f"{studio.base_url}/api/designs/{design_id}/png?{query}",
        headers={"Authorization": f"Bearer {studio.admin_token}"},
    )
    with urllib.request.urlopen(request, timeout=120) as answer:
        assert answer.headers["Content-Type"] == "image/png"
        data: bytes = answer.read()
    return data


def shown_png(page: Page) -> bytes:
    """The picture in the scene's box: an SVG `image` whose href is a data: URL of a PNG, which the
    browser decodes to a picture with pixels."""
    assert page.locator("#scene image").count() == 1
    href = page.get_attribute("#scene image", "href") or ""
    prefix = "data:image/png;base64,"
    assert href.startswith(prefix), href[:60]
    size = page.evaluate(
        "async h => { const i = new Image(); i.src = h; await i.decode(); return [i.naturalWidth, i.naturalHeight]; }",
        href,
    )
    assert size[0] > 100 and size[1] > 100, size
    return base64.b64decode(href[len(prefix) :])


def test_every_world_text_shows_as_text_and_nothing_runs(hostile_studio: Studio, new_context: NewContext) -> None:
    studio = hostile_studio
    page = new_context().new_page()
    watch = Watch()
    watch.attach(page)
    open_studio(page, studio.base_url, studio.admin_token)
    page.wait_for_selector("#worlds-table td")
    assert {HOSTILE_WORLD, HOSTILE_PICTURE_WORLD} <= set(texts(page, "#worlds-table td"))
    (info,) = [w for w in studio.api("GET", "/api/worlds")["worlds"] if w["name"] == HOSTILE_WORLD]
    assert info["features"] == list(HOSTILE_ALL[:4]) and info["has_scene"]

    # Start the design from the page: the world is picked by its (hostile) name.
    page.select_option("#design-world", HOSTILE_WORLD)
    for name, value in SIZES.items():
        page.fill(f'#new-design input[data-size="{name}"]', str(value))
    page.click("#create-design")
    page.wait_for_selector('body[data-view="design"]')
    wait_drawn(page, PROPOSAL_MS)
    wait_idle(page)
    design_id = urllib.parse.unquote(page.url.split("design=", 1)[1])
    design = studio.api("GET", f"/api/designs/{design_id}")
    assert design["world"] == HOSTILE_WORLD and design["features"] == list(HOSTILE_ALL[:4])

    # Text where a world's names go: labels, accessible names, attributes, the scene's titles and text.
    assert texts(page, "#weights label") == design["features"]
    for feature in design["features"]:
        assert weight_slider(page, feature).get_attribute("data-feature") == feature
    assert texts(page, "#add-feature option")[1:] == [HOSTILE_FEATURES["near_lava"]]
    assert HOSTILE_WORLD in (page.text_content("#design-info") or "")
    titles = set(texts(page, "#scene title"))
    assert {HOSTILE_FEATURES["dirt"], HOSTILE_FEATURES["target"], START_LABEL} <= titles
    # A text shape: its text as the element's own text node, its label as its title.
    own = page.eval_on_selector_all(
        "#scene text",
        "xs => xs.map(x => [[...x.childNodes].filter(n => n.nodeType === 3).map(n => n.data).join(''),"
        " x.querySelector('title')?.textContent])",
    )
    assert [SCENE_TEXT, SCENE_TEXT] in own, own
    violations = page.text_content("#violations") or ""
    assert all(name in violations for name in HOSTILE_VIOLATIONS), violations
    assert sorted(texts(page, "#feature-sums tbody tr td:first-child")) == sorted(design["features"])
    assert page.evaluate(INJECTED) == []

    # Move the slider whose name has quotes, then submit: the payloads pass through the answer,
    # the posterior, the proposal's reason and the history.
    before = current_redraw(page)
    weight_slider(page, DIRT).focus()
    weight_slider(page, DIRT).press("End")
    wait_next_redraw(page, before)
    page.click("button#submit")
    page.wait_for_selector("#proposal-score, #message:not(:empty)", state="attached", timeout=PROPOSAL_MS)
    assert (page.text_content("#message") or "") == ""
    wait_idle(page, PROPOSAL_MS)
    state = studio.api("GET", f"/api/designs/{design_id}")
    proposal = state["proposal"]
    assert state["answers"][0]["proxy"][DIRT] > 1e6
    assert texts(page, "#posterior-panel tbody tr td:first-child") == design["features"]
    assert texts(page, "#posterior-panel li:has(.swatch)") == design["features"]
    assert proposal["targets"] and page.text_content("#proposal-targets") == ", ".join(proposal["targets"])
    assert sorted(texts(page, "#proposal table.spreads tbody tr td:first-child")) == sorted(
        s["feature"] for s in proposal["spreads"]
    )
    assert set(proposal["targets"]) <= set(HOSTILE_ALL)
    history = page.text_content("#history") or ""
    assert all(feature in history for feature in design["features"]), history
    shown = page.inner_text("body")
    assert all(payload in shown for payload in (*design["features"], HOSTILE_WORLD))
    assert page.evaluate(INJECTED) == []
    assert page.title() == "ard studio"
    watch.assert_clean()  # no CSP violation either: it would be a console error


def test_a_world_without_a_scene_shows_the_service_picture(hostile_studio: Studio, new_context: NewContext) -> None:
    studio = hostile_studio
    design = studio.api("POST", "/api/designs", {"world": HOSTILE_PICTURE_WORLD, **SIZES})
    assert not design["has_scene"]
    page = new_context().new_page()
    watch = Watch()
    watch.attach(page)
    page.goto(f"{studio.url()}&design={design['id']}")
    wait_drawn(page, PROPOSAL_MS)
    wait_idle(page)

    # The service's picture of the shown weights' plan, in place of the scene's shapes.
    assert page.locator("#scene g.scene-shapes rect").count() == 0
    first = shown_png(page)
    assert first.startswith(PNG_SIGNATURE)
    assert first == png_of(studio, design["id"], "env-0", page_weights(page))

    # A slider's release redraws the picture with the new plan.
    before = current_redraw(page)
    weight_slider(page, DIRT).focus()
    weight_slider(page, DIRT).press("End")
    wait_next_redraw(page, before)
    wait_idle(page)
    moved = shown_png(page)
    assert moved != first
    assert moved == png_of(studio, design["id"], "env-0", page_weights(page))
    assert page.evaluate(INJECTED) == []
    watch.assert_clean()
