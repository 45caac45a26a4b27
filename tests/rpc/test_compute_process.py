"""Updates and proposals in the server's computing process (`ard serve --compute process`, the
default): the same answers as on the server's threads, its threads below the server's priority, a
SIGKILLed process replaced without the client noticing, progress streamed, and a cancelled proposal
leaving its session free (that it stops at its next report there: tests/test_compute_process_calls.py)."""

import os
import signal
import time

import numpy as np
import pytest

from ard_pp_service.client import ArdClient

from .server_helpers import SMALL_SESSION, TRUE_PROXY, start_server

ANSWERS = (["env-0"], ["env-1"])


def computing_process_of(server_pid: int) -> int:
    """The pid of the server's computing process (its child started by multiprocessing's spawn)."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as handle:
                fields = handle.read().rsplit(")", 1)[1].split()
            with open(f"/proc/{entry}/cmdline", "rb") as handle:
                command = handle.read()
        except OSError:
            continue
        if int(fields[1]) == server_pid and b"spawn_main" in command:
            return int(entry)
    raise AssertionError(f"server {server_pid} has no computing process")


def design_loop(client: ArdClient) -> tuple[list[list[float]], list[float]]:
    """Two answers and a proposal: the posterior means after each, and the proposal's score."""
    session = client.create_session(**SMALL_SESSION)
    means = []
    for environments in ANSWERS:
        reply = client.update_belief(session.session_id, TRUE_PROXY, environments)
        means.append([f.mean for f in reply.summary.features])
    result = client.propose_environment(session.session_id, top_k=1)
    return means, [result.proposals[0].score, *result.proposals[0].environment.task]


NICE = 7  # the tests' servers run at 0 (tests/conftest.py): this one names its own


@pytest.fixture(scope="module")
def process_server(tmp_path_factory):
    db = str(tmp_path_factory.mktemp("db") / "ard.sqlite")
    running = start_server(db, "--warm-up", "none", "--compute-nice", str(NICE))
    yield running
    running.stop()


@pytest.fixture(scope="module")
def threads_server(tmp_path_factory):
    db = str(tmp_path_factory.mktemp("db") / "ard.sqlite")
    running = start_server(db, "--warm-up", "none", "--compute", "threads")
    yield running
    running.stop()


def test_the_process_answers_as_the_threads_do_and_runs_below_the_server(process_server, threads_server):
    with ArdClient(process_server.address) as client:
        in_process = design_loop(client)
    with ArdClient(threads_server.address) as client:
        on_threads = design_loop(client)
    np.testing.assert_allclose(in_process[0], on_threads[0], rtol=1e-5)
    np.testing.assert_allclose(in_process[1], on_threads[1], rtol=1e-5)

    child = computing_process_of(process_server.process.pid)
    threads = os.listdir(f"/proc/{child}/task")
    assert len(threads) > 3  # XLA's pools among them: every one of them is lowered
    server_nice = os.getpriority(os.PRIO_PROCESS, process_server.process.pid)
    niceness = {t: os.getpriority(os.PRIO_PROCESS, int(t)) for t in threads}
    assert set(niceness.values()) == {min(19, server_nice + NICE)}, (server_nice, niceness)
    with pytest.raises(AssertionError, match="no computing process"):
        computing_process_of(threads_server.process.pid)


def test_a_killed_computing_process_is_replaced_at_the_same_priority_and_the_session_goes_on(tmp_path):
    running = start_server(str(tmp_path / "ard.sqlite"), "--warm-up", "none", "--compute-nice", str(NICE))
    try:
        with ArdClient(running.address) as client:
            session = client.create_session(**SMALL_SESSION)
            first = client.update_belief(session.session_id, TRUE_PROXY, ["env-0"])
            child = computing_process_of(running.process.pid)
            os.kill(child, signal.SIGKILL)
            deadline = time.monotonic() + 30
            while os.path.exists(f"/proc/{child}/cmdline") and open(f"/proc/{child}/stat").read().split()[2] != "Z":
                assert time.monotonic() < deadline
                time.sleep(0.05)
            second = client.update_belief(session.session_id, TRUE_PROXY, ["env-1"])
            assert (first.version, second.version) == (1, 2)
            replacement = computing_process_of(running.process.pid)
            assert replacement != child
            # Started from a lowered compute thread, it still runs NICE below the server, not 2 * NICE.
            server_nice = os.getpriority(os.PRIO_PROCESS, running.process.pid)
            assert os.getpriority(os.PRIO_PROCESS, replacement) == min(19, server_nice + NICE)
            assert client.propose_environment(session.session_id).proposals
        assert "starting a new one" in running.log() or "retrying an update" in running.log()
    finally:
        running.stop()


def test_progress_streams_back_and_a_cancelled_proposal_frees_its_session(server):
    with ArdClient(server.address) as client:
        session = client.create_session(**{**SMALL_SESSION, "num_candidates": 64})
        client.update_belief(session.session_id, TRUE_PROXY, ["env-0"])
        progress = []
        client.propose_environment(session.session_id, on_progress=lambda d, t: progress.append((d, t)))
        assert len(progress) > 1 and progress[-1][0] == progress[-1][1]

        stream = client.propose_environment_stream(session.session_id, num_candidates=64)
        next(iter(stream))  # the first progress report: the proposal is under way
        stream.cancel()
        # The session's next call is answered (the cancelled call released its lock).
        assert client.update_belief(session.session_id, TRUE_PROXY, ["env-1"]).version == 2
    assert "Traceback" not in server.log()
