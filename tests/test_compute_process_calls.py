"""`ComputeProcess` itself: a real child process computing from a session snapshot, a cancelled call
stopping at its first progress report there, and the library's refusals arriving as themselves."""

import sys
import threading
import time

import numpy as np
import pytest

from ard_pp import design
from ard_pp.env import make_world
from ard_pp_service.compute_process import ComputeProcess
from ard_pp_service.configs import design_config
from ard_pp_service.errors import Cancelled
from ard_pp_service.schemas import SessionSpec
from ard_pp_service.snapshots import state_to_bytes

SIZES = {"num_normalisers": 30, "num_particles": 200, "num_candidates": 64, "num_proposal_particles": 8}


@pytest.fixture(scope="module")
def process():
    running = ComputeProcess(nice=0, threads=2)
    yield running
    running.close()


@pytest.fixture(scope="module")
def snapshot():
    spec = SessionSpec(world="lavaland", **SIZES)
    state = design.start_session(design_config(spec, make_world("lavaland")), seed=0)
    return state_to_bytes(state), state


def test_an_update_then_a_cancelled_proposal_that_stops_at_its_first_progress_report(process, snapshot):
    blob, state = snapshot
    task = [float(x) for x in state.world.initial_tasks()[0]]
    spec = {"proxy": dict(zip(state.world.features, [1.0] * len(state.world.features))), "tasks": [task]}
    updated, summary = process.call("update", blob, 0, spec)
    rows, _warnings = summary
    assert [row["feature"] for row in rows] == list(state.world.features)

    request = {"acquisition": "max_info", "top_k": 1, "num_candidates": 64, "seed": 3}
    reports: list[tuple[int, int]] = []
    whole = process.call("propose", updated, 1, request, on_progress=lambda d, t: reports.append((d, t)))
    assert whole.tasks.shape[0] == 1 and reports[-1][0] == reports[-1][1] and len(reports) >= 2

    # Cancelled before it is sent (the call says so): its first report there raises.
    cancel = threading.Event()
    cancel.set()
    cut: list[tuple[int, int]] = []
    with pytest.raises(Cancelled):
        process.call("propose", updated, 1, request, on_progress=lambda d, t: cut.append((d, t)), cancel=cancel)
    assert cut == []
    # The process goes on answering, and the same proposal again.
    again = process.call("propose", updated, 1, request)
    np.testing.assert_array_equal(again.tasks, whole.tasks)


def test_a_refusal_arrives_as_its_own_exception(process, snapshot):
    blob, state = snapshot
    task = [float(x) for x in state.world.initial_tasks()[0]]
    with pytest.raises(ValueError, match="not_a_feature") as refused:
        process.call("update", blob, 0, {"proxy": {"not_a_feature": 1.0}, "tasks": [task]})
    assert "in the computing process" in "".join(refused.value.__notes__)  # where it was raised
    with pytest.raises(RuntimeError, match="version 5 could not be read"):
        process.call("update", blob, 5, {"proxy": {}, "tasks": [task]})


def _run_state(pid: int) -> str:
    """The process's state letter in /proc ('T': stopped)."""
    with open(f"/proc/{pid}/stat") as stat:
        return stat.read().rsplit(")", 1)[1].split()[0]


def _wait_for(predicate, seconds: float = 10.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the process state from /proc")
def test_an_interactive_call_holds_the_process_at_most_its_longest_hold_and_the_call_still_completes(
    process, snapshot
):
    blob, state = snapshot
    assert process.hold is not None
    task = [float(x) for x in state.world.initial_tasks()[0]]
    proxy = dict(zip(state.world.features, [1.0] * len(state.world.features)))
    updated, _ = process.call("update", blob, 0, {"proxy": proxy, "tasks": [task]})
    # Enough candidates that the proposal is still planning after its first report.
    request = {"acquisition": "max_info", "top_k": 1, "num_candidates": 2000, "seed": 11}
    outcome: list[object] = []
    started = threading.Event()

    def propose() -> None:
        outcome.append(process.call("propose", updated, 1, request, on_progress=lambda d, t: started.set()))

    calling = threading.Thread(target=propose)
    calling.start()
    assert started.wait(120)
    pid = process.pid
    assert pid is not None
    with process.interactive():
        assert not outcome, "the proposal ended before the interactive call: make it longer"
        # Held at once, on this thread (the signal lands within microseconds, not quite at once).
        assert _wait_for(lambda: _run_state(pid) == "T", 0.9 * process.hold.max_hold_s)
        # Held at most max_hold_s even while the interactive call goes on, then let go.
        assert _wait_for(lambda: _run_state(pid) != "T", 2 * process.hold.max_hold_s + 1)
    calling.join(120)
    assert _run_state(pid) != "T"
    alone = process.call("propose", updated, 1, request)  # the same proposal, never held
    np.testing.assert_array_equal(outcome[0].tasks, alone.tasks)  # type: ignore[attr-defined]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads the process state from /proc")
def test_a_large_call_sent_to_the_held_process_waits_for_it_without_deadlock(process, snapshot):
    """A snapshot larger than the pipe's buffer, sent while the process is held, blocks its sender
    until the hold ends; letting the process go must not wait for that sender."""
    blob, state = snapshot
    task = [float(x) for x in state.world.initial_tasks()[0]]
    proxy = dict(zip(state.world.features, [1.0] * len(state.world.features)))
    updated, _ = process.call("update", blob, 0, {"proxy": proxy, "tasks": [task]})
    request = {"acquisition": "max_info", "top_k": 1, "num_candidates": 2000, "seed": 12}
    started = threading.Event()
    proposed: list[object] = []
    refused: list[BaseException] = []

    def propose() -> None:
        proposed.append(process.call("propose", updated, 1, request, on_progress=lambda d, t: started.set()))

    def send_junk() -> None:
        try:
            process.call("update", b"\0" * 8_000_000, 0, {"proxy": proxy, "tasks": [task]})
        except Exception as error:  # not a snapshot: refused there, once it reads it
            refused.append(error)

    proposing = threading.Thread(target=propose)
    proposing.start()
    assert started.wait(120)
    sender = threading.Thread(target=send_junk)
    with process.interactive():
        assert _wait_for(lambda: _run_state(process.pid) == "T", 0.9 * process.hold.max_hold_s)
        sender.start()  # blocks in the pipe while the process is held
        time.sleep(0.05)
    sender.join(30)
    assert not sender.is_alive() and isinstance(refused[0], RuntimeError)
    proposing.join(120)
    assert proposed and not process.hold.holding
