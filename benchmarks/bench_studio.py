"""The studio as a person feels it: from a slider's release to the redrawn trajectory in real
Chromium (the page's own clock: `data-requested-at` -> `data-drawn-at` on `path#trajectory`), one
user per world, then several participants at once while some of them ask for proposals: all their
pages in this machine's Chromium, and one page here with the others' browsers elsewhere (their
requests through the API, as their pages send them).

Starts a real `ard studio` (which starts its own `ard serve`) on free ports over a temporary home,
once per `--executors` value (where the service's updates and proposals plan: with `local`, in the
service's computing process; with `processes`, on its threads with the planning in worker processes
at a lower priority), with `--lock-memory` unless `--no-lock-memory`; each run measures its own
single-user baseline. Goal: p95 <= 100 ms for one user, <= 200 ms with 8 at once, and (issue 24) within twice
the same run's single-user p95.

    python -m benchmarks.bench_studio --json
"""

from __future__ import annotations

import argparse
import math
import os
import random
import tempfile
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from playwright.sync_api import Browser, Page, Response, sync_playwright

from ard_pp_service.launcher import SMALL_SESSION
from tests.studio.browser_fixtures import VIEWPORT, launch_chromium
from tests.studio.page_helpers import current_redraw, open_studio, slider, wait_drawn, wait_next_redraw
from tests.studio.studio_stack import ApiError, Studio, percentiles, propose, start_studio

from .common import emit, provenance

OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "studio.json")
GOAL_SINGLE_P95_MS = 100.0
WARM_UP_MOVES = 6
# The designs that ask for proposals meanwhile are small (the service benchmark's sizes), so each
# takes several answer-and-proposal rounds during the moves instead of one long one.
PROPOSER_SIZES = {k: v for k, v in SMALL_SESSION.items() if k != "seed"}


@dataclass
class Failures:
    """The page's refused or failed API requests (status >= 400, or no answer); and its plan
    answers, whose `compute_ms` is the service's share of each redraw."""

    requests: list[str] = field(default_factory=list)
    plans: list[Response] = field(default_factory=list)

    def compute_ms(self) -> list[float]:
        """The service's compute time of each plan the pages got (read before their pages close)."""
        return [float(r.json()["compute_ms"]) for r in self.plans if r.ok]

    def watch(self, page: Page) -> None:
        def answered(response: Response) -> None:
            if "/api/" in response.url and response.status >= 400:
                self.requests.append(f"{response.status} {response.request.method} {response.url}")
            elif response.request.method == "POST" and response.url.endswith("/plan"):
                self.plans.append(response)

        page.on("response", answered)
        page.on("requestfailed", lambda r: self.requests.append(f"failed {r.method} {r.url}: {r.failure}"))


def create_design(studio: Studio, world: str, seed: int, sizes: dict[str, int] | None = None) -> dict[str, Any]:
    """A design on `world` with its default planner (and the service's default sizes unless given)."""
    body = {"world": world, "mode": "independent", **(sizes or {}), "seed": seed}
    design: dict[str, Any] = studio.api("POST", "/api/designs", body)
    return design


def open_design(page: Page, studio: Studio, design_id: str) -> None:
    open_studio(page, studio.base_url, f"{studio.admin_token}&design={design_id}", timeout_ms=300_000)
    wait_drawn(page, 300_000)  # a world's first plan may compile


def moves_for(features: list[str], count: int) -> list[tuple[str, str]]:
    """`count` single-step slider moves that stay near the start: each feature right then left."""
    pattern = [(f, key) for f in features for key in ("ArrowRight", "ArrowLeft")]
    return [pattern[i % len(pattern)] for i in range(count)]


def release(page: Page, feature: str, key: str) -> None:
    """A person's key press on the feature's slider: focus it, press `key` (a release). Not
    Playwright's `locator.press`, whose actionability checks (layout reads, hit tests) cost the
    browser and Playwright's driver about 3 ms of CPU a move (measured with 8 pages), on the cores
    being measured, that no person's browser spends."""
    page.evaluate("(selector) => document.querySelector(selector).focus()", slider(feature))
    page.keyboard.press(key)


def single_user(browser: Browser, studio: Studio, world: str, moves: int) -> dict[str, Any]:
    design = create_design(studio, world, seed=1)
    context = browser.new_context(viewport=VIEWPORT)
    failures = Failures()
    try:
        page = context.new_page()
        failures.watch(page)
        started = time.perf_counter()
        open_design(page, studio, design["id"])
        first_draw_s = time.perf_counter() - started
        latencies = []
        for index, (feature, key) in enumerate(moves_for(design["features"], WARM_UP_MOVES + moves)):
            if index == WARM_UP_MOVES:
                failures.plans.clear()
            before = current_redraw(page)
            release(page, feature, key)
            redraw = wait_next_redraw(page, before, 60_000)
            if index >= WARM_UP_MOVES:
                latencies.append(redraw.latency_ms)
        compute = failures.compute_ms()
    finally:
        context.close()
    return {
        "world": world,
        "planner": "default",
        "first_draw_s": round(first_draw_s, 2),
        "release_to_redraw": percentiles(latencies),
        "service_plan_compute": percentiles(compute),
        "failed_requests": failures.requests,
    }


def concurrent_users(
    browser: Browser, studio: Studio, world: str, participants: int, moves: int, proposers: int
) -> dict[str, Any]:
    """`participants` contexts on as many designs; each round every page releases a slider at once,
    then each redraw is awaited; meanwhile `proposers` of the designs take answers and ask for
    proposals through the API in threads of their own."""
    designs = [
        create_design(studio, world, seed=10 + i, sizes=PROPOSER_SIZES if i < proposers else None)
        for i in range(participants)
    ]
    failures = Failures()
    contexts = [browser.new_context(viewport=VIEWPORT) for _ in designs]
    pages = [context.new_page() for context in contexts]
    for page, design in zip(pages, designs):
        failures.watch(page)
        open_design(page, studio, design["id"])
    for page, design in zip(pages, designs):  # warm: every page once
        for feature, key in moves_for(design["features"], 2):
            before = current_redraw(page)
            release(page, feature, key)
            wait_next_redraw(page, before, 60_000)

    failures.plans.clear()
    stop = threading.Event()
    proposal_seconds: list[float] = []
    api_failures: list[str] = []

    def ask(design: dict[str, Any]) -> None:
        answer_and_propose(studio, design, stop, proposal_seconds, api_failures)

    threads = [threading.Thread(target=ask, args=(d,), daemon=True) for d in designs[:proposers]]
    for thread in threads:
        thread.start()
    latencies = []
    started = time.perf_counter()
    try:
        plans = [moves_for(d["features"], moves) for d in designs]
        for step in range(moves):
            befores = [current_redraw(page) for page in pages]
            for page, plan in zip(pages, plans):
                feature, key = plan[step]
                release(page, feature, key)
            for page, before in zip(pages, befores):
                latencies.append(wait_next_redraw(page, before, 120_000).latency_ms)
        compute = failures.compute_ms()
    finally:
        stop.set()
        for thread in threads:
            thread.join(timeout=600)
        for context in contexts:
            context.close()
    return {
        "world": world,
        "participants": participants,
        "moves_each": moves,
        "asking_for_proposals": proposers,
        "proposer_sizes": PROPOSER_SIZES,
        "seconds": round(time.perf_counter() - started, 1),
        "release_to_redraw": percentiles(latencies),
        "service_plan_compute": percentiles(compute),
        "proposals": {"count": len(proposal_seconds), **percentiles([s * 1000 for s in proposal_seconds])},
        "failed_requests": len(failures.requests) + len(api_failures),
        "failures": (failures.requests + api_failures)[:20],
    }


def answer_and_propose(
    studio: Studio, design: dict[str, Any], stop: threading.Event, seconds: list[float], failures: list[str]
) -> None:
    """Until `stop`: answer with the prior's centre on the current environment, then ask for the next
    one (each proposal's seconds into `seconds`, refusals into `failures`)."""
    proxy = {f: 1.0 for f in design["features"]}
    environment = design.get("current_environment_id") or design["environments"][0]["id"]
    while not stop.is_set():
        try:
            state = studio.api(
                "POST", f"/api/designs/{design['id']}/answers", {"environment_id": environment, "proxy": proxy}
            )
            started = time.perf_counter()
            proposal = propose(studio, design["id"])
            seconds.append(time.perf_counter() - started)
            environment = proposal["environment_id"] or state["current_environment_id"]
        except (ApiError, OSError) as error:
            failures.append(repr(error)[:300])
            time.sleep(0.5)


def keep_planning(
    studio: Studio,
    design: dict[str, Any],
    stop: threading.Event,
    seed: int,
    latencies: list[float],
    failures: list[str],
) -> None:
    """Until `stop`: what a participant's page asks on each slider release (one plan of new weights on
    the design's environment), at a person's pace (a release every 50-250 ms after the last answer)."""
    generator = random.Random(seed)
    environment = design["environments"][0]["id"]
    while not stop.is_set():
        weights = {f: math.exp(generator.uniform(-3.0, 3.0)) for f in design["features"]}
        started = time.perf_counter()
        try:
            studio.api(
                "POST", f"/api/designs/{design['id']}/plan", {"environment_ids": [environment], "weights": weights}
            )
            latencies.append((time.perf_counter() - started) * 1000)
        except (ApiError, OSError) as error:
            failures.append(repr(error)[:300])
        stop.wait(generator.uniform(0.05, 0.25))


def remote_participants(
    browser: Browser, studio: Studio, world: str, participants: int, moves: int, proposers: int
) -> dict[str, Any]:
    """One measured page among `participants`, the others' browsers elsewhere: they reach the studio
    as their pages would (a plan per slider release, at a person's pace, through the API in threads
    of their own), and `proposers` of them take answers and ask for proposals meanwhile. So this
    machine runs the studio, the service and one browser, as a studio serving people on their own
    computers does, where the all-pages-here rows also run 8 pages' drawing on the same cores."""
    designs = [
        create_design(studio, world, seed=30 + i, sizes=PROPOSER_SIZES if 0 < i <= proposers else None)
        for i in range(participants)
    ]
    failures = Failures()
    context = browser.new_context(viewport=VIEWPORT)
    stop = threading.Event()
    proposal_seconds: list[float] = []
    others_ms: list[float] = []
    api_failures: list[str] = []
    threads = [
        threading.Thread(target=keep_planning, args=(studio, d, stop, i, others_ms, api_failures), daemon=True)
        for i, d in enumerate(designs[1 + proposers :])
    ]
    threads += [
        threading.Thread(target=answer_and_propose, args=(studio, d, stop, proposal_seconds, api_failures), daemon=True)
        for d in designs[1 : 1 + proposers]
    ]
    latencies = []
    started = time.perf_counter()
    try:
        page = context.new_page()
        failures.watch(page)
        open_design(page, studio, designs[0]["id"])
        for feature, key in moves_for(designs[0]["features"], WARM_UP_MOVES):
            before = current_redraw(page)
            release(page, feature, key)
            wait_next_redraw(page, before, 60_000)
        for thread in threads:
            thread.start()
        time.sleep(1.0)  # every other participant under way
        failures.plans.clear()
        started = time.perf_counter()
        for feature, key in moves_for(designs[0]["features"], moves):
            before = current_redraw(page)
            release(page, feature, key)
            latencies.append(wait_next_redraw(page, before, 120_000).latency_ms)
        compute = failures.compute_ms()
    finally:
        stop.set()
        for thread in threads:
            thread.join(timeout=600)
        context.close()
    return {
        "world": world,
        "participants": participants,
        "browsers_here": 1,
        "moves": moves,
        "asking_for_proposals": proposers,
        "proposer_sizes": PROPOSER_SIZES,
        "seconds": round(time.perf_counter() - started, 1),
        "release_to_redraw": percentiles(latencies),
        "service_plan_compute": percentiles(compute),
        "others_plan_round_trip": percentiles(others_ms),
        "proposals": {"count": len(proposal_seconds), **percentiles([s * 1000 for s in proposal_seconds])},
        "failed_requests": len(failures.requests) + len(api_failures),
        "failures": (failures.requests + api_failures)[:20],
    }


class LoadSampler:
    """The machine's 1-minute load average every `every_s` seconds while a run lasts (the benchmark
    shares its cores with whatever else runs)."""

    def __init__(self, every_s: float = 5.0) -> None:
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._every_s = every_s
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def _sample(self) -> None:
        while True:
            self.samples.append(os.getloadavg()[0])
            if self._stop.wait(self._every_s):
                return

    def __enter__(self) -> LoadSampler:
        self.start = [round(x, 2) for x in os.getloadavg()]
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join()
        self.end = [round(x, 2) for x in os.getloadavg()]

    def summary(self) -> dict[str, Any]:
        """(1, 5, 15 min) at the start and end, and the 1-minute figure's mean and max meanwhile."""
        return {
            "start": self.start,
            "end": self.end,
            "one_minute_during": {
                "mean": round(sum(self.samples) / max(1, len(self.samples)), 2),
                "max": round(max(self.samples, default=0.0), 2),
                "samples": len(self.samples),
            },
        }


def warm_up_proposals(studio: Studio, world: str, proposers: int, seconds: float) -> int:
    """`proposers` designs answering and proposing for `seconds` (their programs compile meanwhile);
    returns how many proposals they made."""
    designs = [create_design(studio, world, seed=90 + i, sizes=PROPOSER_SIZES) for i in range(proposers)]
    stop = threading.Event()
    made: list[float] = []
    failures: list[str] = []
    threads = [
        threading.Thread(target=answer_and_propose, args=(studio, d, stop, made, failures), daemon=True)
        for d in designs
    ]
    for thread in threads:
        thread.start()
    time.sleep(seconds)
    stop.set()
    for thread in threads:
        thread.join(timeout=600)
    if failures:
        raise RuntimeError(f"the proposals' warm-up failed: {failures[:3]}")
    return len(made)


def row_label(kind: str, row: dict[str, Any]) -> str:
    """A concurrent row's name in `meets_goal` and the ratios."""
    label = f"{kind}, {row['asking_for_proposals']} asking for proposals"
    return label + (", their programs compiled" if row.get("proposers_compiled") else "")


def p95(row: dict[str, Any]) -> float:
    value: float = row["release_to_redraw"].get("p95_ms", float("inf"))
    return value


def run_suite(args: argparse.Namespace, executor: str) -> dict[str, Any]:
    """Every measurement of one studio whose service plans its background work with `executor`
    (`ard serve --executor`); the single-user rows are this run's own baseline."""
    with tempfile.TemporaryDirectory(prefix="ard-bench-studio-") as home, LoadSampler() as load:
        extra = ("--lock-memory",) if args.lock_memory else ()
        studio = start_studio(home, *extra, env={**os.environ, "ARD_EXECUTOR": executor})
        try:
            with sync_playwright() as playwright:
                browser = launch_chromium(playwright)
                single = [single_user(browser, studio, w, args.moves) for w in args.worlds.split(",") if w]
                # Plans alone, then with some participants' answers and proposals computing meanwhile.
                together = [
                    concurrent_users(
                        browser, studio, args.concurrent_world, args.participants, args.participant_moves, proposers
                    )
                    for proposers in sorted({0, args.proposers})
                ]
                elsewhere = [
                    remote_participants(
                        browser, studio, args.concurrent_world, args.participants, args.moves, proposers
                    )
                    for proposers in sorted({0, args.proposers})
                ]
                if args.proposers and args.proposer_warm_up > 0:
                    # A study under way: the proposers' programs (each evidence size's inference
                    # step) compiled by earlier designs, so their rounds compute without pause.
                    warm_up_proposals(studio, args.concurrent_world, args.proposers, args.proposer_warm_up)
                    for rows, measure, moves in (
                        (together, concurrent_users, args.participant_moves),
                        (elsewhere, remote_participants, args.moves),
                    ):
                        row = measure(browser, studio, args.concurrent_world, args.participants, moves, args.proposers)
                        rows.append({**row, "proposers_compiled": True})
                browser.close()
        finally:
            studio.stop()

    worst_single = max((p95(row) for row in single), default=0.0)
    return {
        "executor": executor,
        "lock_memory": args.lock_memory,
        "single_user": single,
        "concurrent": together,
        "concurrent_browsers_elsewhere": elsewhere,
        "meets_goal": {
            "single": worst_single <= GOAL_SINGLE_P95_MS,
            "concurrent": all(p95(row) <= 2 * GOAL_SINGLE_P95_MS for row in together),
            "concurrent_browsers_elsewhere": all(p95(row) <= 2 * GOAL_SINGLE_P95_MS for row in elsewhere),
            # The stricter reading: within twice the single-user p95 measured in this run.
            "concurrent_within_2x_measured_single": {
                row_label(kind, row): p95(row) <= 2 * worst_single
                for kind, rows in (("browsers here", together), ("browsers elsewhere", elsewhere))
                for row in rows
            },
        },
        "concurrent_p95_over_single_p95": {
            row_label(kind, row): round(p95(row) / worst_single, 2)
            for kind, rows in (("browsers here", together), ("browsers elsewhere", elsewhere))
            for row in rows
        },
        # The machine's load (1, 5, 15 min) before and after, and meanwhile: the benchmark shares its cores.
        "load_average": load.summary(),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--out", default=OUT, help="where the report goes ('' for nowhere)")
    parser.add_argument("--worlds", default="lavaland,highway", help="comma-separated")
    parser.add_argument("--moves", type=int, default=50, help="timed slider releases per world, one user")
    parser.add_argument("--participants", type=int, default=8)
    parser.add_argument("--participant-moves", type=int, default=12, help="releases per participant at once")
    parser.add_argument("--proposers", type=int, default=2, help="participants asking for proposals meanwhile")
    parser.add_argument("--concurrent-world", default="lavaland")
    parser.add_argument(
        "--proposer-warm-up",
        type=float,
        default=30.0,
        help="seconds of answers and proposals on other designs before the proposals rows are measured "
        "again with their programs compiled (0: not)",
    )
    parser.add_argument(
        "--executors",
        default="local,processes",
        help="comma-separated `ard serve --executor` values: one whole run (a new studio) each, in this order",
    )
    parser.add_argument(
        "--lock-memory",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="start the studio with --lock-memory (default), as on a host that pages out idle memory",
    )
    args = parser.parse_args()

    runs = [run_suite(args, executor) for executor in args.executors.split(",") if executor]
    report = {
        "benchmark": "studio",
        "what": "slider release -> redrawn trajectory in Chromium, page clock (performance.now)",
        "goal": {"single_p95_ms": GOAL_SINGLE_P95_MS, "concurrent_p95_ms": 2 * GOAL_SINGLE_P95_MS},
        "runs": runs,
        **provenance(),
    }

    def table() -> None:
        for run in runs:
            load = run["load_average"]["one_minute_during"]
            lock = "on" if run.get("lock_memory") else "off"
            print(
                f"--executor {run['executor']}, --lock-memory {lock} "
                f"(load average meanwhile: mean {load['mean']}, max {load['max']})"
            )
            for row in run["single_user"]:
                r = row["release_to_redraw"]
                print(f"{row['world']:>9}, 1 user: p50 {r['p50_ms']:.1f} ms, p95 {r['p95_ms']:.1f} ms (n={r['n']})")
            for row in run["concurrent"]:
                r = row["release_to_redraw"]
                compiled = " (compiled)" if row.get("proposers_compiled") else ""
                print(
                    f"{row['world']:>9}, {row['participants']} at once, {row['asking_for_proposals']} asking for "
                    f"proposals{compiled}: p50 {r['p50_ms']:.1f} ms, p95 {r['p95_ms']:.1f} ms (n={r['n']}), "
                    f"{row['proposals']['count']} proposals, {row['failed_requests']} failed requests"
                )
            for row in run["concurrent_browsers_elsewhere"]:
                r = row["release_to_redraw"]
                compiled = " (compiled)" if row.get("proposers_compiled") else ""
                print(
                    f"{row['world']:>9}, {row['participants']} at once (1 browser here), "
                    f"{row['asking_for_proposals']} asking for proposals{compiled}: p50 {r['p50_ms']:.1f} ms, p95 "
                    f"{r['p95_ms']:.1f} ms (n={r['n']}), {row['proposals']['count']} proposals, "
                    f"{row['failed_requests']} failed requests"
                )

    emit(report, args.out or None, args.json, table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
