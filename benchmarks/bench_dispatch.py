"""Why `ard serve` runs JAX computations inline: a small computation's latency beside long ones.

Two threads 10 below the measuring one (as `ard serve --compute-nice` puts its compute threads)
run a long computation (matrix products, ~0.1 s each) in a loop, while the measuring thread times
a small computation (a 64 x 64 product chain) and a Lavaland plan, each every 20 ms. Once with
JAX's default asynchronous dispatch and once inline (`ard_pp_service.app.run_computations_inline`),
each in a fresh process (the CPU client keeps the mode it starts with), and once with nothing
running beside them.

    python -m benchmarks.bench_dispatch --json [--out benchmarks/results/bench_dispatch.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from typing import Any

from .common import emit, provenance

MODES = ("async, alone", "async, beside 2 long", "inline, alone", "inline, beside 2 long")


def measure(inline: bool, beside: bool, repeats: int) -> dict[str, Any]:
    """In this (fresh) process: p50/p95 (ms) of the small computation and of a Lavaland plan."""
    from ard_pp_service.app import run_computations_inline

    run_computations_inline(inline)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ard_pp.env import make_world
    from ard_pp.plan import plan_trajectories

    @jax.jit
    def long(x: jax.Array) -> jax.Array:
        for _ in range(4):
            x = jnp.tanh(x @ x) * 0.5
        return x

    @jax.jit
    def small(y: jax.Array) -> jax.Array:
        for _ in range(20):
            y = jnp.tanh(y @ y.T) * 0.1
        return y.sum()

    world = make_world("lavaland")
    task = world.deploy_tasks()[:1]
    weights = np.ones((1, len(world.features)), np.float32)
    x, y = jnp.ones((1200, 1200), jnp.float32), jnp.ones((64, 64), jnp.float32)
    long(x).block_until_ready()
    small(y).block_until_ready()
    plan_trajectories(weights, task, None, world)
    stop = threading.Event()

    def compute() -> None:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 10)  # as a compute thread of the server
        while not stop.is_set():
            long(x).block_until_ready()

    threads = [threading.Thread(target=compute) for _ in range(2 if beside else 0)]
    for thread in threads:
        thread.start()
    time.sleep(1.0)
    small_ms, plan_ms = [], []
    for index in range(repeats):
        started = time.perf_counter()
        small(y + index).block_until_ready()
        small_ms.append(1e3 * (time.perf_counter() - started))
        started = time.perf_counter()
        plan_trajectories(weights * (1 + 0.01 * index), task, None, world)
        plan_ms.append(1e3 * (time.perf_counter() - started))
        time.sleep(0.02)
    stop.set()
    for thread in threads:
        thread.join()

    def stats(values: list[float]) -> dict[str, float]:
        return {"p50_ms": float(np.percentile(values, 50)), "p95_ms": float(np.percentile(values, 95))}

    return {"small_computation": stats(small_ms), "lavaland_plan": stats(plan_ms)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--out", default=None)
    parser.add_argument("--repeats", type=int, default=150)
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)  # one mode, in a fresh process
    args = parser.parse_args(argv)
    if args.child is not None:
        print(json.dumps(measure("inline" in args.child, "beside" in args.child, args.repeats)))
        return 0
    rows = {}
    for mode in MODES:
        command = [sys.executable, "-m", "benchmarks.bench_dispatch", "--child", mode, "--repeats", str(args.repeats)]
        done = subprocess.run(
            command, capture_output=True, text=True, check=True, env={**os.environ, "JAX_PLATFORMS": "cpu"}
        )
        rows[mode] = json.loads(done.stdout.strip().splitlines()[-1])
    result = {
        "benchmark": "bench_dispatch",
        "what": "latency of a small computation and a Lavaland plan beside two threads (nice +10) running "
        "~0.1 s computations, with JAX's asynchronous dispatch and inline",
        "repeats": args.repeats,
        "rows": rows,
        **provenance(),
    }

    def table() -> None:
        for mode, row in rows.items():
            cells = ", ".join(f"{name} p50 {v['p50_ms']:.2f} / p95 {v['p95_ms']:.2f} ms" for name, v in row.items())
            print(f"{mode:<24} {cells}")

    emit(result, args.out, args.json, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
