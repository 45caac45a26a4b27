"""Service overhead and concurrency: UpdateBelief and GetSession latency (p50/p99) over the compute
the library does for them, and throughput with 16 concurrent clients on different sessions.

The server reports each update's library compute time in trailing metadata (ard-compute-ms); the
overhead is the client-observed latency minus that: serialisation, validation, locking, the SQLite
transaction and the network stack.

    python -m benchmarks.bench_service --json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time

import numpy as np

from ard_pp.env import make_world
from ard_pp_service.client import ArdClient
from ard_pp_service.launcher import SMALL_SESSION, start_server

from .common import emit, provenance

TRUE_PROXY = dict(make_world("highway").true_weights)


def percentiles(values) -> dict:
    values = np.asarray(values) * 1000
    return {"p50_ms": float(np.percentile(values, 50)), "p99_ms": float(np.percentile(values, 99)), "n": len(values)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--updates", type=int, default=30, help="updates timed in the latency run")
    parser.add_argument("--clients", type=int, default=16)
    parser.add_argument("--updates-per-client", type=int, default=4)
    parser.add_argument("--out", default=None)
    parser.add_argument(
        "--only-restart", action="store_true", help="only the cold/warm start and restore-after-restart rows"
    )
    parser.add_argument("--restart-updates", type=int, default=20, help="updates of the session that is restored")
    args = parser.parse_args()
    if args.only_restart:
        report = {"benchmark": "service-restart", **restart_rows(args), "session_sizes": SMALL_SESSION}
        report.update(provenance())
        emit(report, args.out, args.json, lambda: print(json.dumps(report, indent=2)))
        return 0

    deploy = make_world("highway").deploy_tasks()
    tasks = deploy[:: len(deploy) // (args.updates + 2)]
    with tempfile.TemporaryDirectory() as folder:
        server = start_server(os.path.join(folder, "ard.sqlite"), "--workers", "4")
        try:
            with ArdClient(server.address) as client:
                session = client.create_session(**SMALL_SESSION).session_id
                client.update_belief(session, TRUE_PROXY, [tasks[0]])  # warm: compiles the shapes
                client.update_belief(session, TRUE_PROXY, [tasks[1]])
                latencies, computes = [], []
                for task in tasks[2 : 2 + args.updates]:
                    started = time.perf_counter()
                    _, call = client.stub.UpdateBelief.with_call(
                        _request(session, task), metadata=client.metadata, timeout=120
                    )
                    latencies.append(time.perf_counter() - started)
                    trailing = dict(call.trailing_metadata())
                    computes.append(float(trailing["ard-compute-ms"]) / 1000)
                overheads = np.array(latencies) - np.array(computes)
                get_latencies = []
                for _ in range(200):
                    started = time.perf_counter()
                    client.get_session(session)
                    get_latencies.append(time.perf_counter() - started)

            errors, done = [], []

            def worker(index: int) -> None:
                try:
                    with ArdClient(server.address) as own:
                        mine = own.create_session(**{**SMALL_SESSION, "seed": index}).session_id
                        for k in range(args.updates_per_client):
                            own.update_belief(mine, TRUE_PROXY, [tasks[(index + k) % len(tasks)]], timeout=600)
                            own.get_session(mine)
                            done.append(1)
                except Exception as error:  # counted and reported, not raised
                    errors.append(repr(error))

            started = time.perf_counter()
            threads = [threading.Thread(target=worker, args=(i,)) for i in range(args.clients)]
            for thread in threads:
                thread.start()
            for thread in threads:
                thread.join()
            concurrent_s = time.perf_counter() - started
        finally:
            server.stop()

    report = {
        "benchmark": "service",
        "update_belief_latency": percentiles(latencies),
        "update_belief_compute": percentiles(computes),
        "update_belief_overhead": percentiles(overheads),
        "get_session_latency": percentiles(get_latencies),
        "concurrent": {
            "clients": args.clients,
            "updates_per_client": args.updates_per_client,
            "seconds": concurrent_s,
            "updates_per_s": len(done) / concurrent_s,
            "completed": len(done),
            "errors": errors,
        },
        "session_sizes": SMALL_SESSION,
        **provenance(),
    }

    def table() -> None:
        o, g, c = report["update_belief_overhead"], report["get_session_latency"], report["concurrent"]
        print(f"UpdateBelief overhead beyond compute: p50 {o['p50_ms']:.1f} ms, p99 {o['p99_ms']:.1f} ms")
        print(f"GetSession latency: p50 {g['p50_ms']:.2f} ms, p99 {g['p99_ms']:.2f} ms")
        errors = len(c["errors"])
        print(f"{c['clients']} concurrent clients: {c['completed']} updates in {c['seconds']:.1f} s, {errors} errors")

    emit(report, args.out, args.json, table)
    return 0


def restart_rows(args) -> dict:
    """Cold vs warm start (JAX's persistent compilation cache), and after a restart the first call on
    a session of `--restart-updates` updates vs the first call on a session of one update (each the
    first call of a freshly started server): what restoring costs per stored update."""
    deploy = make_world("highway").deploy_tasks()
    tasks = deploy[:: len(deploy) // (args.restart_updates + 4)]

    def started_server(folder: str, cache: str):
        return start_server(os.path.join(folder, "ard.sqlite"), "--compilation-cache", cache)

    def start_to_first_update(folder: str, cache: str) -> float:
        started = time.perf_counter()
        server = started_server(folder, cache)
        try:
            with ArdClient(server.address) as client:
                session = client.create_session(**SMALL_SESSION).session_id
                client.update_belief(session, TRUE_PROXY, [tasks[0]], timeout=600)
                return time.perf_counter() - started
        finally:
            server.stop()

    def first_proposal(folder: str, cache: str, session: str) -> float:
        server = started_server(folder, cache)
        try:
            with ArdClient(server.address) as client:
                started = time.perf_counter()
                client.propose_environment(session, timeout=600)
                return time.perf_counter() - started
        finally:
            server.stop()

    with tempfile.TemporaryDirectory() as folder:
        cache = os.path.join(folder, "jax-cache")
        for name in ("cold", "warm", "restart"):
            os.makedirs(os.path.join(folder, name))
        cold = start_to_first_update(os.path.join(folder, "cold"), cache)  # the cache starts empty
        warm = start_to_first_update(os.path.join(folder, "warm"), cache)
        restart = os.path.join(folder, "restart")
        server = started_server(restart, cache)
        try:
            with ArdClient(server.address) as client:
                long = client.create_session(**SMALL_SESSION).session_id
                for task in tasks[: args.restart_updates]:
                    client.update_belief(long, TRUE_PROXY, [task], timeout=600)
                short = client.create_session(**SMALL_SESSION).session_id
                client.update_belief(short, TRUE_PROXY, [tasks[0]], timeout=600)
                client.propose_environment(short, timeout=600)  # compiled once, into the cache
        finally:
            server.stop()
        restored_long = first_proposal(restart, cache, long)
        restored_short = first_proposal(restart, cache, short)
    return {
        "start_to_first_update_cold_s": cold,
        "start_to_first_update_warm_s": warm,
        "restored_session_updates": args.restart_updates,
        "first_call_after_restart_long_session_s": restored_long,
        "first_call_after_restart_one_update_session_s": restored_short,
        "long_minus_short_s": restored_long - restored_short,
        "target_long_minus_short_s": 2.0,
    }


def _request(session: str, task) -> object:
    import uuid

    from ard_pp_service.ard.v1 import ard_pb2 as pb
    from ard_pp_service.client import environment_ref

    return pb.UpdateBeliefRequest(
        session_id=session, proxy=TRUE_PROXY, environments=[environment_ref(task)], request_id=uuid.uuid4().hex
    )


if __name__ == "__main__":
    sys.exit(main())
