"""The interactive-first policy (`ard_pp_service.interactive_first.Hold`) on a fake clock."""

from __future__ import annotations

import pytest

from ard_pp_service.interactive_first import Hold


class FakeWork:
    """Background work that records when it was stopped and let go."""

    def __init__(self, clock: FakeClock, busy: bool = True) -> None:
        self.clock = clock
        self.busy = busy
        self.stopped = False
        self.events: list[tuple[str, float]] = []

    def stop(self) -> bool:
        assert not self.stopped, "stopped twice without a resume"
        if not self.busy:
            return False
        self.stopped = True
        self.events.append(("stop", self.clock.now))
        return True

    def resume(self) -> None:
        assert self.stopped, "resumed without a stop"
        self.stopped = False
        self.events.append(("resume", self.clock.now))


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


def hold_for(work: FakeWork, clock: FakeClock) -> Hold:
    return Hold(work.stop, work.resume, grace_s=0.01, max_hold_s=0.2, min_run_s=0.05, clock=clock, timer=False)


def test_an_interactive_call_holds_the_work_until_its_grace_ends(clock: FakeClock) -> None:
    work = FakeWork(clock)
    hold = hold_for(work, clock)
    with hold.interactive():
        assert work.stopped  # at once, on the caller's thread
        clock.now += 0.003
    assert hold.holding
    assert hold.tick() == pytest.approx(100.013)  # the grace's end
    clock.now += 0.005
    hold.tick()
    assert work.stopped
    clock.now += 0.006
    hold.tick()
    assert not work.stopped
    assert work.events == [("stop", 100.0), ("resume", pytest.approx(100.014))]
    assert hold.holds == 1 and hold.held_s == pytest.approx(0.014)


def test_calls_that_never_rest_still_leave_the_work_its_share(clock: FakeClock) -> None:
    """Held at most max_hold_s at a stretch, then running at least min_run_s: a fifth of the time."""
    work = FakeWork(clock)
    hold = hold_for(work, clock)
    hold.enter()  # and never leaves
    running = 0.0
    for _ in range(1000):  # 1 s in steps of 1 ms
        clock.now += 0.001
        if not work.stopped:
            running += 0.001
        hold.tick()
    assert running == pytest.approx(0.2, abs=0.01)
    held = [b - a for (k, a), (_, b) in zip(work.events, work.events[1:]) if k == "stop"]
    assert held and max(held) <= 0.2 + 1e-9
    hold.leave()


def test_a_call_soon_after_a_release_waits_for_the_minimum_run(clock: FakeClock) -> None:
    work = FakeWork(clock)
    hold = hold_for(work, clock)
    hold.enter()
    clock.now += 0.25
    assert hold.tick() == pytest.approx(100.25 + 0.05)  # let go at 0.2 s; held again from 0.25 s
    assert not work.stopped
    hold.leave()
    hold.enter()  # a new call within the minimum run: not held yet
    assert not work.stopped
    clock.now += 0.05
    hold.tick()
    assert work.stopped
    hold.leave()


def test_idle_work_is_not_stopped(clock: FakeClock) -> None:
    work = FakeWork(clock, busy=False)
    hold = hold_for(work, clock)
    with hold.interactive():
        assert not work.stopped and not hold.holding
    assert hold.tick() is None and work.events == []


def test_close_lets_the_work_go_for_good(clock: FakeClock) -> None:
    work = FakeWork(clock)
    hold = hold_for(work, clock)
    hold.enter()
    assert work.stopped
    hold.close()
    assert not work.stopped
    hold.enter()
    assert not work.stopped
    hold.leave()
    hold.leave()


def test_the_timer_thread_lets_the_work_go_after_the_grace() -> None:
    import threading

    released = threading.Event()
    hold = Hold(lambda: True, released.set, grace_s=0.01, max_hold_s=0.5, min_run_s=0.05)
    with hold.interactive():
        pass
    assert released.wait(5), "not let go after the grace"
    hold.close()


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="max_hold_s"):
        Hold(lambda: True, lambda: None, max_hold_s=0, timer=False)
