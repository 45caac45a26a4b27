"""The studio's page in a real browser (the system's Chromium) over a real studio and service.

What a person does: move a weight (mouse and keyboard) and see the plan of those weights drawn;
submit by keyboard alone and see the next proposal with its reason; reload and find the same
state; revisit the history; every control has an accessible name; the highway and Lavaland draw;
the admin starts a design and a study from the page; its participant designs and rates, blinded.
"""

from __future__ import annotations

import math
import re
from typing import Any

import pytest
from playwright.sync_api import Page

from .browser_fixtures import NewContext
from .conftest import SMALL_DESIGN
from .page_helpers import (
    alert_text,
    current_redraw,
    move_slider_by_keyboard,
    move_slider_by_mouse,
    open_studio,
    slider,
    wait_drawn,
    wait_idle,
    wait_next_redraw,
)
from .studio_stack import ApiError, Studio

PROPOSAL_MS = 300_000  # a first proposal compiles the world's acquisition (slow on a busy machine)
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e-?\d+)?")


def create_design(studio: Studio, **overrides: Any) -> dict[str, Any]:
    design: dict[str, Any] = studio.api("POST", "/api/designs", {**SMALL_DESIGN, **overrides})
    return design


def open_design(page: Page, studio: Studio, design_id: str) -> None:
    page.goto(f"{studio.url()}&design={design_id}")
    wait_drawn(page, PROPOSAL_MS)
    wait_idle(page)


def page_weights(page: Page) -> dict[str, float]:
    """The weights the sliders show (they move log weights)."""
    values = page.eval_on_selector_all(
        "input[type=range][data-feature]", "xs => xs.map(x => [x.getAttribute('data-feature'), x.value])"
    )
    return {str(name): math.exp(float(value)) for name, value in values}


def drawn_points(page: Page, selector: str = "path#trajectory") -> list[tuple[float, float]]:
    """The points of a drawn path's `d` ("M x y L x y ...")."""
    numbers = [float(n) for n in NUMBER.findall(page.get_attribute(selector, "d") or "")]
    return list(zip(numbers[::2], numbers[1::2]))


def planned_points(studio: Studio, design_id: str, environment_id: str, weights: dict[str, float]) -> list[Any]:
    answer = studio.api(
        "POST", f"/api/designs/{design_id}/plan", {"environment_ids": [environment_id], "weights": weights}
    )
    return [tuple(p) for p in answer["plans"][0]["positions"]]


def assert_draws_the_plan(page: Page, studio: Studio, design_id: str, environment_id: str) -> None:
    """The page's trajectory is the service's plan of the weights its sliders show."""
    assert page.get_attribute("path#trajectory", "data-environment-id") == environment_id
    expected = planned_points(studio, design_id, environment_id, page_weights(page))
    drawn = drawn_points(page)
    assert len(drawn) == len(expected) > 1
    assert all(math.isclose(a, b, abs_tol=1e-3) for p, q in zip(drawn, expected) for a, b in zip(p, q)), (
        drawn,
        expected,
    )


def wait_for(page: Page, selector: str, timeout_ms: float = PROPOSAL_MS) -> None:
    """Wait for `selector`, failing at once with the page's alert should one come first."""
    page.wait_for_selector(f"{selector}, #message:not(:empty)", state="attached", timeout=timeout_ms)
    assert alert_text(page) == ""
    page.wait_for_selector(selector, state="attached", timeout=timeout_ms)


def focus_by_tab(page: Page, selector: str, limit: int = 60) -> None:
    """Press Tab until the element `selector` has the focus."""
    for _ in range(limit):
        if page.evaluate("s => document.activeElement === document.querySelector(s)", selector):
            return
        page.keyboard.press("Tab")
    raise AssertionError(f"{selector} never got the focus by Tab")


def test_first_paint_and_moving_weights_redraws_their_plan(studio: Studio, new_context: NewContext) -> None:
    page = new_context().new_page()
    open_studio(page, studio.base_url, studio.admin_token)
    assert page.get_attribute("body", "data-view") == "admin"
    paint = page.evaluate("performance.getEntriesByName('first-contentful-paint')[0]?.startTime ?? null")
    assert paint is not None and paint < 1000, paint
    page.wait_for_selector("#worlds-table td:text-is('lavaland')")

    design = create_design(studio)
    did = design["id"]
    open_design(page, studio, did)
    assert page.get_attribute("body", "data-view") == "design"
    scene = studio.api("GET", f"/api/designs/{did}/scene?environment_id=env-0")["scene"]
    assert page.locator("#scene g.scene-shapes > *").count() == len(scene["shapes"])
    assert page.locator("#scene rect title", has_text="lava").count() == sum(
        s["label"] == "lava" for s in scene["shapes"]
    )
    assert_draws_the_plan(page, studio, did, "env-0")
    before = drawn_points(page)

    # The mouse: drag a thumb and release; the number field shows the weight itself. Dear dirt
    # sends the walk around it (on env-0 only the dirt weight changes the plan from all ones).
    redraw = move_slider_by_mouse(page, "dirt", 0.95)
    assert 0 <= redraw.latency_ms < 30_000
    dirt = page_weights(page)["dirt"]
    assert dirt > math.exp(10)
    shown = float(page.input_value('input[type=number][data-feature-number="dirt"]'))
    assert math.isclose(shown, dirt, rel_tol=1e-3)
    assert_draws_the_plan(page, studio, did, "env-0")
    around = drawn_points(page)
    assert around != before

    # The keyboard: Home puts a weight at the bottom of the prior box, arrows move it by steps.
    move_slider_by_keyboard(page, "dirt", "Home")
    assert math.isclose(page_weights(page)["dirt"], math.exp(design["prior_low"]), rel_tol=1e-9)
    assert drawn_points(page) == before
    move_slider_by_keyboard(page, "dirt", "ArrowRight", presses=3)
    assert page_weights(page)["dirt"] > math.exp(design["prior_low"])
    assert_draws_the_plan(page, studio, did, "env-0")

    # A typed weight (the number field) is planned exactly.
    before_typed = current_redraw(page)
    page.fill('input[type=number][data-feature-number="lava"]', "0.25")
    page.press('input[type=number][data-feature-number="lava"]', "Enter")
    wait_next_redraw(page, before_typed)
    assert math.isclose(page_weights(page)["lava"], 0.25, rel_tol=0.06)  # the slider snaps to its steps
    # One beyond the prior box is clamped to it, and the field says so.
    before_typed = current_redraw(page)
    page.fill('input[type=number][data-feature-number="lava"]', "1e9")
    page.press('input[type=number][data-feature-number="lava"]', "Enter")
    wait_next_redraw(page, before_typed)
    top = math.exp(design["prior_high"])
    assert math.isclose(page_weights(page)["lava"], top, rel_tol=1e-9)
    assert math.isclose(float(page.input_value('input[type=number][data-feature-number="lava"]')), top, rel_tol=1e-3)

    # The time scrubber moves the robot's marker along the trajectory.
    last = len(drawn_points(page)) - 1
    page.fill("input[type=range]#time", str(last))
    x, y = drawn_points(page)[last]
    marker = page.eval_on_selector("#scene circle.agent", "c => [+c.getAttribute('cx'), +c.getAttribute('cy')]")
    assert math.isclose(marker[0], x, abs_tol=1e-3) and math.isclose(marker[1], y, abs_tol=1e-3)
    assert alert_text(page) == ""


def test_by_keyboard_alone_a_round_then_reload_and_history(studio: Studio, new_context: NewContext) -> None:
    design = create_design(studio)
    did = design["id"]
    page = new_context().new_page()
    open_design(page, studio, did)

    # Every control is reachable by Tab.
    page.focus("body")
    seen: set[str] = set()
    for _ in range(40):
        page.keyboard.press("Tab")
        seen.add(page.evaluate("document.activeElement.id || document.activeElement.tagName"))
    wanted = {"time", "play", "submit", "acquisition", "add-feature"}
    ids = [f"weight-{i}-{f}" for i, f in enumerate(design["features"])]
    wanted |= set(ids) | {f"{i}-number" for i in ids}
    assert wanted <= seen, wanted - seen

    # Change a weight with the arrows, then submit with Enter.
    page.focus("body")
    focus_by_tab(page, slider("target"))
    before = current_redraw(page)
    page.keyboard.press("ArrowRight")
    page.keyboard.press("ArrowRight")
    wait_next_redraw(page, before)
    # The focused control is visibly marked.
    assert page.eval_on_selector(slider("target"), "e => getComputedStyle(e).outlineStyle") != "none"
    # Feature augmentation: the world's extra feature joins with this answer, with a control of its
    # own at once (at the prior box's centre, weight 1) whose weight the answer carries.
    weights = page_weights(page)
    focus_by_tab(page, "select#add-feature")
    page.keyboard.press("ArrowDown")
    assert page.input_value("select#add-feature") == "near_lava"
    proxy = page_weights(page)
    assert proxy == {**weights, "near_lava": 1.0}
    focus_by_tab(page, "button#submit")
    page.keyboard.press("Enter")
    wait_for(page, "#proposal-score")
    wait_idle(page, PROPOSAL_MS)

    state = studio.api("GET", f"/api/designs/{did}")
    proposal = state["proposal"]
    assert state["answers"][0]["proxy"] == proxy and state["answers"][0]["add_feature"] == "near_lava"
    assert proposal is not None and state["features"] == [*design["features"], "near_lava"]
    assert page_weights(page) == proxy and page.locator(".weight.pending").count() == 0
    score = page.text_content("#proposal-score") or ""
    assert "expected information gain" in score and "±" in score
    assert page.text_content("#proposal-targets") == ", ".join(proposal["targets"])
    assert page.locator("path.sample-trajectory").count() == len(proposal["samples"]) > 0
    assert page.get_attribute("path#trajectory", "data-environment-id") == proposal["environment_id"]
    assert_draws_the_plan(page, studio, did, proposal["environment_id"])
    assert page.locator("#posterior canvas").count() >= 1
    warnings = state["rounds"][-1]["summary"]["warnings"]
    if warnings:
        assert page.locator("#warnings li").all_text_contents() == warnings

    # A reload finds the same state: proposal, reason, history, weights, environment.
    page.reload()
    wait_drawn(page)
    wait_idle(page)
    assert page.text_content("#proposal-score") == score
    assert page.locator("path.sample-trajectory").count() == len(proposal["samples"])
    assert page.locator("#history button.history-item").count() == 1
    assert page_weights(page) == proxy
    assert page.get_attribute("path#trajectory", "data-environment-id") == proposal["environment_id"]

    # The history: revisit env-0 with the proxy answered there, then come back.
    move_slider_by_keyboard(page, "lava", "Home")
    edited = page_weights(page)
    before = current_redraw(page)
    page.click("#history button.history-item")
    wait_next_redraw(page, before)
    assert page.get_attribute("path#trajectory", "data-environment-id") == "env-0"
    assert page_weights(page) == proxy
    assert_draws_the_plan(page, studio, did, "env-0")
    assert page.is_disabled("button#submit")
    before = current_redraw(page)
    page.click("#back-to-current")
    wait_next_redraw(page, before)
    assert page.get_attribute("path#trajectory", "data-environment-id") == proposal["environment_id"]
    assert page_weights(page) == edited and page.is_enabled("button#submit")


def test_every_control_has_a_name_and_errors_are_alerts(studio: Studio, new_context: NewContext) -> None:
    design = create_design(studio, mode="joint")
    did = design["id"]
    page = new_context().new_page()
    open_design(page, studio, did)
    for feature in design["features"]:
        assert page.get_by_role("slider", name=f"weight of {feature}", exact=True).count() == 1
        assert page.get_by_role("spinbutton", name=f"weight of {feature} (number)").count() == 1
    assert page.get_by_role("slider", name="Time step").count() == 1
    assert page.get_by_role("button", name="Submit").count() == 1
    unnamed = page.evaluate(
        """() => [...document.querySelectorAll('input, select, textarea, button')].filter(e => {
            const label = e.getAttribute('aria-label') || [...(e.labels || [])].map(l => l.textContent).join('');
            return !(label.trim() || (e.tagName === 'BUTTON' && e.textContent.trim()));
        }).map(e => e.outerHTML.slice(0, 80))"""
    )
    assert unnamed == []

    # Joint mode: every environment so far with the weights' plan, the shown one as #trajectory.
    ids = [e["id"] for e in design["environments"]]
    assert sorted(page.eval_on_selector_all("path.trajectory", "ps => ps.map(p => p.dataset.environmentId)")) == sorted(
        ids
    )
    assert page.locator("path#trajectory.trajectory").count() == 1

    # A refused request shows the server's message in the alert line.
    page.goto(f"{studio.url()}&design=no-such-design")
    wait_idle(page)
    with pytest.raises(ApiError) as refused:
        studio.api("GET", "/api/designs/no-such-design")
    message = alert_text(page)
    assert refused.value.body["error"]["message"] in message
    assert page.locator("#message[role=alert]").count() == 1


def test_the_highway_draws_with_moving_cars(studio: Studio, new_context: NewContext) -> None:
    design = create_design(studio, world="highway", planner="quick")
    did = design["id"]
    page = new_context().new_page()
    open_design(page, studio, did)
    assert_draws_the_plan(page, studio, did, "env-0")
    cars = page.locator("#scene g.moving")
    assert cars.count() >= 1
    page.fill("input[type=range]#time", "0")
    start = cars.first.get_attribute("transform")
    page.fill("input[type=range]#time", page.get_attribute("input[type=range]#time", "max") or "0")
    assert cars.first.get_attribute("transform") != start
    # Play runs the time steps to the end, then stops.
    page.fill("input[type=range]#time", "0")
    page.click("button#play")
    assert page.get_attribute("button#play", "aria-pressed") == "true"
    page.wait_for_selector('button#play[aria-pressed="false"]', timeout=30_000)
    assert page.input_value("input[type=range]#time") == page.get_attribute("input[type=range]#time", "max")
    move_slider_by_keyboard(page, "speed", "End")
    assert_draws_the_plan(page, studio, did, "env-0")


def test_the_admin_starts_a_design_and_a_study_whose_participant_designs_and_rates_blinded(
    studio: Studio, new_context: NewContext
) -> None:
    admin = new_context().new_page()
    open_studio(admin, studio.base_url, studio.admin_token)

    # A free design from the page: it opens at once, drawn.
    admin.select_option("#design-world", "lavaland")
    for name in ("num_particles", "num_normalisers", "seed"):
        admin.fill(f'#new-design input[data-size="{name}"]', str(SMALL_DESIGN[name]))
    admin.click("#create-design")
    admin.wait_for_selector('body[data-view="design"]')
    wait_drawn(admin, PROPOSAL_MS)
    design_id = re.search(r"design=([\w-]+)", admin.url).group(1)  # type: ignore[union-attr]
    assert studio.api("GET", f"/api/designs/{design_id}")["world"] == "lavaland"

    # A study from the page; its name and statements are the admin's text, shown as text.
    name = '<img src=x onerror="document.title=1"> study & "co"'
    statements = ["It does <b>what</b> I meant.", "I would deploy it."]
    admin.click("#home")
    admin.wait_for_selector('body[data-view="admin"]')
    wait_idle(admin)
    admin.fill("#study-name", name)
    admin.select_option("#study-world", "lavaland")
    admin.uncheck("#study-acquisition-max_info")
    admin.uncheck("#study-acquisition-difficult")
    admin.fill("#study-rounds", "1")
    admin.fill("#study-participants", "1")
    admin.fill("#study-statements", "\n".join(statements))
    for size in ("num_particles", "num_normalisers", "num_candidates", "num_proposal_particles", "rejuvenation_steps"):
        admin.fill(f'#new-study input[data-size="{size}"]', str(SMALL_DESIGN[size]))
    admin.click("#create-study")
    link = admin.wait_for_selector("a.participant-link").get_attribute("href") or ""
    assert "#token=" in link

    person = new_context().new_page()
    person.goto(link)
    person.wait_for_selector('body[data-view="participant"][data-step="design"]')
    wait_drawn(person, PROPOSAL_MS)
    wait_idle(person)
    assert person.text_content("main h1") == name and person.locator("main img").count() == 0
    assert person.title() == "ard studio"
    text = person.inner_text("body") + person.content()
    assert "random" not in text and "max_info" not in text  # blinded: the block's letter only
    assert "Block A" in (person.text_content("#design-title") or "")
    assert person.locator("#acquisition").count() == 0

    person.click("button#submit")
    wait_for(person, 'body[data-step="rate"]')
    wait_drawn(person, PROPOSAL_MS)
    wait_idle(person)
    legends = person.locator("fieldset.rating legend").all_text_contents()
    assert legends == statements
    for i in range(len(statements)):
        radios = person.locator(f'fieldset.rating input[type=radio][name="rating-{i}"]')
        assert [radios.nth(k).get_attribute("value") for k in range(radios.count())] == [str(v) for v in range(1, 8)]
    person.check('input[type=radio][name="rating-0"][value="6"]')
    # The second by keyboard: focus its first radio, arrow to 3 (arrows select within a group).
    person.focus('input[type=radio][name="rating-1"][value="1"]')
    person.keyboard.press("Space")
    person.keyboard.press("ArrowRight")
    person.keyboard.press("ArrowRight")
    assert person.is_checked('input[type=radio][name="rating-1"][value="3"]')
    person.click("button#submit-rating")
    # On to tune the proxy on the proposed environment (its last step, and done, are
    # test_study_page's).
    wait_for(person, 'body[data-step="design"]')
    wait_drawn(person, PROPOSAL_MS)
    wait_idle(person)
    assert "round 1 of 1" in (person.text_content("#design-title") or "")

    # The admin sees the participant's progress.
    # (Other tests' studies may be listed too, on a shared studio: this one's section.)
    this_study = admin.locator(".study").filter(has_text='study & "co"')
    this_study.locator("button.refresh-study").click()
    this_study.locator("td:text-is('step 3 of 4 (design, block A)')").wait_for()
    (study,) = [s for s in studio.api("GET", "/api/studies")["studies"] if s["name"] == name]
    (progress,) = [p["progress"] for p in studio.api("GET", f"/api/studies/{study['id']}")["participants"]]
    assert progress["num_answers"] == 1 and progress["num_ratings"] == 1 and not progress["done"]
