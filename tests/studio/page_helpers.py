"""Helpers that drive the studio's page through its DOM contract (see docs/studio.md).

The page marks `body[data-busy]` while a request is pending and sets `data-requested-at` /
`data-drawn-at` (performance.now() values, ms) on `path#trajectory` after each redraw; these helpers
wait on those marks rather than on sleeps. The studio's Content-Security-Policy forbids eval: give
`wait_for_function` a function (`"() => ..."`), never a bare expression (Playwright evals those on
each poll, which the page refuses).
"""

from __future__ import annotations

from dataclasses import dataclass

from playwright.sync_api import Page

TIMEOUT_MS = 30_000
IDLE = "body:not([data-busy])"
TRAJECTORY = "path#trajectory"


@dataclass(frozen=True)
class Redraw:
    """One slider release and the redraw it caused (page clock, ms)."""

    requested_at: float
    drawn_at: float

    @property
    def latency_ms(self) -> float:
        return self.drawn_at - self.requested_at


def slider(feature: str) -> str:
    return f'input[type=range][data-feature="{feature}"]'


def open_studio(page: Page, base_url: str, token: str, path: str = "/", timeout_ms: float = TIMEOUT_MS) -> None:
    """Open the studio with `token` (in the URL fragment, as `ard studio` prints it) and wait until idle."""
    page.goto(f"{base_url.rstrip('/')}{path}#token={token}")
    wait_idle(page, timeout_ms)


def wait_idle(page: Page, timeout_ms: float = TIMEOUT_MS) -> None:
    """Wait until no request of the page is pending (`body:not([data-busy])`)."""
    page.wait_for_selector(IDLE, state="attached", timeout=timeout_ms)


def wait_drawn(page: Page, timeout_ms: float = TIMEOUT_MS) -> Redraw:
    """Wait until the trajectory has been drawn once (for a freshly opened design)."""
    page.wait_for_selector(f"{TRAJECTORY}[data-drawn-at]", state="attached", timeout=timeout_ms)
    return last_redraw(page)


def last_redraw(page: Page) -> Redraw:
    marks = page.eval_on_selector(
        TRAJECTORY, "p => [p.getAttribute('data-requested-at'), p.getAttribute('data-drawn-at')]"
    )
    return Redraw(float(marks[0] or "nan"), float(marks[1] or "nan"))


def wait_next_redraw(page: Page, before: Redraw | None, timeout_ms: float = TIMEOUT_MS) -> Redraw:
    """Wait for the redraw after `before` (`current_redraw` taken before the release)."""
    # The redraw for the latest request: both marks moved on and the drawing is not older than it
    # (a response to an earlier request drawn late does not count).
    old = ["", ""] if before is None else [repr(before.requested_at), repr(before.drawn_at)]
    page.wait_for_function(
        """([selector, oldRequested, oldDrawn]) => {
            const p = document.querySelector(selector);
            if (!p) return false;
            const r = p.getAttribute('data-requested-at'), d = p.getAttribute('data-drawn-at');
            if (r === null || d === null) return false;
            if (parseFloat(r) === parseFloat(oldRequested) || parseFloat(d) === parseFloat(oldDrawn)) return false;
            return parseFloat(d) >= parseFloat(r);
        }""",
        arg=[TRAJECTORY, old[0], old[1]],
        timeout=timeout_ms,
    )
    return last_redraw(page)


def current_redraw(page: Page) -> Redraw | None:
    """The marks of the last redraw, or None before the first."""
    if page.query_selector(f"{TRAJECTORY}[data-drawn-at]") is None:
        return None
    return last_redraw(page)


def move_slider_by_keyboard(
    page: Page, feature: str, key: str = "ArrowRight", presses: int = 1, timeout_ms: float = TIMEOUT_MS
) -> Redraw:
    """Focus the feature's slider, press `key` `presses` times (each press is a release), and wait for
    the trajectory of the last one."""
    before = current_redraw(page)
    handle = page.locator(slider(feature))
    handle.focus()
    for _ in range(presses):
        handle.press(key)
    return wait_next_redraw(page, before, timeout_ms)


def move_slider_by_mouse(page: Page, feature: str, fraction: float, timeout_ms: float = TIMEOUT_MS) -> Redraw:
    """Drag the feature's slider thumb to `fraction` (0..1) of its track, release, and wait for the
    trajectory of the release."""
    before = current_redraw(page)
    handle = page.locator(slider(feature))
    handle.scroll_into_view_if_needed()
    box = handle.bounding_box()
    if box is None:
        raise AssertionError(f"slider {feature!r} is not visible")
    where = page.eval_on_selector(
        slider(feature), "s => (parseFloat(s.value) - parseFloat(s.min)) / (parseFloat(s.max) - parseFloat(s.min))"
    )
    y = box["y"] + box["height"] / 2
    # The thumb's centre travels over the track less one thumb width (about the track's height).
    inset = min(box["height"] / 2, box["width"] / 4)

    def x_of(f: float) -> float:
        return box["x"] + inset + f * (box["width"] - 2 * inset)

    page.mouse.move(x_of(float(where)), y)
    page.mouse.down()
    page.mouse.move(x_of(fraction), y, steps=4)
    page.mouse.up()
    return wait_next_redraw(page, before, timeout_ms)


def set_slider(page: Page, feature: str, value: float, timeout_ms: float = TIMEOUT_MS) -> Redraw:
    """Set the feature's slider to `value` (its input and change events, as one release) and wait for
    the redraw."""
    before = current_redraw(page)
    page.locator(slider(feature)).fill(repr(float(value)))
    return wait_next_redraw(page, before, timeout_ms)


def slider_features(page: Page) -> list[str]:
    """The features that have a slider on the page, in page order."""
    return [
        str(name)
        for name in page.eval_on_selector_all(
            "input[type=range][data-feature]", "xs => xs.map(x => x.getAttribute('data-feature'))"
        )
    ]


def alert_text(page: Page) -> str:
    """The text of `#message[role=alert]` ('' when none is shown)."""
    node = page.query_selector("#message[role=alert]")
    return "" if node is None else (node.text_content() or "").strip()
