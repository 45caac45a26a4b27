"""Playwright fixtures over the system's Chromium, for the studio's browser tests.

Import them into a conftest or a test module (`from tests.studio.browser_fixtures import browser,
new_context`). One Playwright and one Chromium per test module (a second or so to start): while
Playwright's sync API runs, its event loop is the thread's running loop, so it must end with the
browser tests of its module, before another module's tests (on the same xdist worker) call
`asyncio.run`. It drives that loop on a greenlet of the calling thread, so the fixtures refuse to start where
an asyncio loop already runs in this thread (Playwright would fail later with a vaguer message), and
every page call must come from the test's thread (servers belong in their own processes/threads).
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from playwright.sync_api import Browser, BrowserContext, Playwright, sync_playwright

CHROMIUM = os.environ.get("ARD_CHROMIUM", "/usr/bin/chromium")
# Headless and quiet: nothing the browser would fetch on its own (updates, sync, QUIC probes), no
# GPU process (none here), and no sandbox when running as root (Chromium refuses to start otherwise).
CHROMIUM_ARGS = [
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
VIEWPORT = {"width": 1280, "height": 860}

NewContext = Callable[..., BrowserContext]


def chromium_args() -> list[str]:
    """The command-line flags for Chromium in these tests (with `--no-sandbox` as root)."""
    return [*CHROMIUM_ARGS, *(["--no-sandbox"] if os.geteuid() == 0 else [])]


def launch_chromium(playwright: Playwright, **options: Any) -> Browser:
    """The system Chromium, headless; fails (never skips) with how to install it when it is missing."""
    if not os.access(CHROMIUM, os.X_OK):
        raise RuntimeError(
            f"the studio's browser tests need Chromium at {CHROMIUM} (Playwright's own download cannot work "
            "offline): `make test` installs it as root (apt-get install chromium); or set ARD_CHROMIUM"
        )
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=chromium_args(), **options)


def _no_running_loop() -> None:
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return
    raise RuntimeError("Playwright's sync API cannot run inside an asyncio loop: run the page calls off the loop")


@pytest.fixture(scope="module")
def playwright_instance() -> Iterator[Playwright]:
    """One Playwright driver per test module. Not per process: while it runs, its event loop is the
    thread's running loop, so a later module's `asyncio.run` on the same worker would fail."""
    _no_running_loop()
    with sync_playwright() as playwright:
        yield playwright


@pytest.fixture(scope="module")
def browser(playwright_instance: Playwright) -> Iterator[Browser]:
    """One headless system Chromium per test module."""
    chromium = launch_chromium(playwright_instance)
    try:
        yield chromium
    finally:
        chromium.close()


@pytest.fixture
def new_context(browser: Browser) -> Iterator[NewContext]:
    """A factory of fresh BrowserContexts (separate storage: one per participant), closed after the
    test. Keyword arguments go to `Browser.new_context` (default viewport 1280x860)."""
    contexts: list[BrowserContext] = []

    def make(**options: Any) -> BrowserContext:
        options.setdefault("viewport", VIEWPORT)
        context = browser.new_context(**options)
        contexts.append(context)
        return context

    yield make
    for context in contexts:
        try:
            context.close()
        except Exception:  # noqa: BLE001 - a context whose browser already went away is closed
            pass
