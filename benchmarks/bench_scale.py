"""Planner throughput versus parallel resources: local threads, local JAX devices, Ray workers.

    python -m benchmarks.bench_scale                 # table
    python -m benchmarks.bench_scale --out benchmarks/results/bench_scale.json \
        --plot benchmarks/results/bench_scale.png

Every row runs in its own process (the device count is fixed when JAX starts; each Ray row needs
its own local cluster), plans the same batch with the same planner preset and reports the best of
a few steady-state runs after a warm-up. Rows also check that their plans equal the first row's,
so this is a consistency run of the executors as well. On a machine with few cores the rows
mostly show the overhead of each way of parallelising; with more cores, devices or machines they
show the scaling.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

from .common import emit, provenance, with_chunk_sizes

HERE = os.path.dirname(os.path.abspath(__file__))


def measure_here(args) -> dict:
    """One row, in this process: plan the batch `args.repeats` times through the chosen executor."""
    import jax

    from ard_pp.env import make_world, true_weight_vector
    from ard_pp.executors import LocalExecutor, RayExecutor
    from ard_pp.plan import plan_trajectories

    world = make_world(args.world)
    base = world.planner_presets[args.planner] if args.planner else world.default_planner
    config = with_chunk_sizes(base, args.chunk_sizes)
    deploy = world.deploy_tasks()
    tasks = deploy[np.random.default_rng(0).choice(len(deploy), args.batch, replace=len(deploy) < args.batch)]
    true_weights = true_weight_vector(world)
    weights = np.tile(true_weights, (len(tasks), 1))
    if args.measure == "ray":
        root = os.path.dirname(HERE)
        executor = RayExecutor(
            num_workers=args.count,
            init_kwargs={"num_cpus": args.count, "runtime_env": {"env_vars": {"PYTHONPATH": root}}},
        )
    else:
        executor = LocalExecutor(num_threads=args.threads)
    started = time.perf_counter()
    result = plan_trajectories(weights, tasks, config, world, executor=executor)
    warmup = time.perf_counter() - started
    times = []
    for _ in range(args.repeats):
        started = time.perf_counter()
        plan_trajectories(weights, tasks, config, world, executor=executor)
        times.append(time.perf_counter() - started)
    if args.measure == "ray":
        executor.shutdown()
    return {
        "executor": args.measure,
        "devices": jax.local_device_count(),
        "threads": args.threads,
        "ray_workers": args.count if args.measure == "ray" else None,
        "traj_per_s": args.batch / min(times),
        "seconds_best": min(times),
        "warmup_s": warmup,
        "controls_checksum": float(np.abs(result.controls).sum()),
        "controls": result.controls.tolist() if args.keep_controls else None,
        "rewards": result.rewards(true_weights).tolist() if args.keep_controls else None,
    }


def run_row(args, label: str, extra: list[str], env: dict) -> dict:
    command = [sys.executable, os.path.abspath(__file__), *extra, "--keep-controls", *common_flags(args)]
    print(f"measuring {label} ...", file=sys.stderr, flush=True)
    out = subprocess.run(command, capture_output=True, text=True, env={**os.environ, **env})
    if out.returncode != 0:
        return {"label": label, "error": out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "failed"}
    row = json.loads(out.stdout.strip().splitlines()[-1])
    row["label"] = label
    return row


def common_flags(args) -> list[str]:
    flags = ["--batch", str(args.batch), "--repeats", str(args.repeats), "--world", args.world]
    flags += ["--planner", args.planner] if args.planner else []
    return flags + (["--chunk-sizes", args.chunk_sizes] if args.chunk_sizes else [])


def plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    good = [row for row in rows if "traj_per_s" in row]
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.barh([row["label"] for row in good], [row["traj_per_s"] for row in good], color="tab:blue")
    ax.set_xlabel("trajectories / s")
    ax.invert_yaxis()
    ax.set_title("planner throughput by executor")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--out", default=None)
    parser.add_argument("--plot", default=None, help="write a bar chart here (PNG)")
    parser.add_argument("--batch", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--world", default="highway", help="an installed world (`ard worlds`)")
    parser.add_argument("--planner", default=None, help="one of the world's planner presets (default: its default)")
    parser.add_argument("--chunk-sizes", default=None)
    parser.add_argument("--devices", default="1,2,4", help="host device counts for the sharded rows")
    parser.add_argument("--ray-workers", default="1,2", help="Ray worker counts (skipped without Ray)")
    # Internal: measure one row in this process and print it as JSON.
    parser.add_argument("--measure", choices=["local", "ray"], default=None, help=argparse.SUPPRESS)
    parser.add_argument("--threads", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--count", type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument("--keep-controls", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()

    if args.measure:
        print(json.dumps(measure_here(args)))
        return 0

    cores = os.cpu_count() or 1
    rows = [run_row(args, "local, 1 thread, 1 device", ["--measure", "local", "--threads", "1"], {})]
    rows.append(run_row(args, f"local, {cores} threads, 1 device", ["--measure", "local"], {}))
    for count in (int(c) for c in args.devices.split(",")):
        if count > 1:
            flags = {"XLA_FLAGS": f"--xla_force_host_platform_device_count={count}"}
            rows.append(run_row(args, f"local, {cores} threads, {count} host devices", ["--measure", "local"], flags))
    try:
        import ray  # noqa: F401

        for count in (int(c) for c in args.ray_workers.split(",")):
            label = f"ray, {count} worker{'s' if count > 1 else ''}"
            rows.append(run_row(args, label, ["--measure", "ray", "--count", str(count)], {}))
    except ImportError:
        rows.append({"label": "ray", "error": "not installed (pip install 'ard-pp[ray]')"})

    # Different bucket shapes compile to different programs: an ulp here and there, which Adam's
    # sign-like steps can grow on a few ill-conditioned pairs. The reward gap says whether it matters.
    baseline = np.asarray(rows[0]["controls"]) if "controls" in rows[0] else None
    baseline_rewards = np.asarray(rows[0]["rewards"]) if "rewards" in rows[0] else None
    for row in rows:
        controls, rewards = row.pop("controls", None), row.pop("rewards", None)
        if baseline is not None and controls is not None:
            row["max_control_difference_vs_first_row"] = float(np.abs(np.asarray(controls) - baseline).max())
            gap = np.abs(np.asarray(rewards) - baseline_rewards) / np.maximum(np.abs(baseline_rewards), 1.0)
            row["max_relative_reward_difference_vs_first_row"] = float(gap.max())
            row["pairs_with_identical_controls"] = float(
                np.mean(np.abs(np.asarray(controls) - baseline).max(axis=(1, 2)) < 1e-5)
            )
        if "traj_per_s" in row:
            row["speedup_vs_first_row"] = row["traj_per_s"] / rows[0]["traj_per_s"]

    report = {
        "benchmark": "scale",
        "world": args.world,
        "planner": args.planner,
        "batch": args.batch,
        "rows": rows,
        **provenance(),
    }
    if args.plot:
        plot(rows, args.plot)

    def table() -> None:
        print(f"{'executor':<36} {'traj/s':>9} {'speedup':>8} {'max |Δu| vs first':>18} {'max rel. Δreward':>17}")
        for row in rows:
            if "error" in row:
                print(f"{row['label']:<36} error: {row['error']}")
                continue
            print(
                f"{row['label']:<36} {row['traj_per_s']:>9.0f} {row['speedup_vs_first_row']:>8.2f} "
                f"{row.get('max_control_difference_vs_first_row', float('nan')):>18.2e} "
                f"{row.get('max_relative_reward_difference_vs_first_row', float('nan')):>17.2e}"
            )

    emit(report, args.out, args.json, table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
