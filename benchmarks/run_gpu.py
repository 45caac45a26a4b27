"""Run the planner, proposal and inference benchmarks on a GPU, printing the same JSON as on CPU.

    pip install -e '.[cuda]'                   # jax with CUDA 12
    python -m benchmarks.run_gpu               # writes benchmarks/results/gpu/*.json, prints a summary

A GPU wants large batches in one program, so the planner runs with large buckets (`--chunk-sizes`);
everything else is the CPU benchmarks' code unchanged. Exits with status 2 and a message when JAX
sees no GPU (pass --allow-cpu to run the same suite anyway, e.g. to try the script).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))

SUITE = [
    ("bench_planner", ["--json"]),
    ("bench_proposal", ["--json"]),
    ("bench_inference", ["--json", "--quick"]),
]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out-dir", default=os.path.join(HERE, "results", "gpu"))
    parser.add_argument("--chunk-sizes", default="1,256,2048,8192", help="planner buckets on the GPU")
    parser.add_argument("--only", default=None, help="comma-separated subset of " + ",".join(n for n, _ in SUITE))
    parser.add_argument("--timeout", type=int, default=900, help="seconds per benchmark")
    parser.add_argument("--allow-cpu", action="store_true", help="run even when JAX has no GPU")
    args = parser.parse_args()

    import jax

    backend = jax.default_backend()
    if backend != "gpu" and not args.allow_cpu:
        print(f"JAX sees no GPU (backend {backend!r}, devices {jax.devices()}); install jax with CUDA", file=sys.stderr)
        return 2
    os.makedirs(args.out_dir, exist_ok=True)
    wanted = set(args.only.split(",")) if args.only else {name for name, _ in SUITE}
    summary = {"backend": backend, "devices": [str(d) for d in jax.devices()], "date": time.strftime("%Y-%m-%d")}
    for name, flags in SUITE:
        if name not in wanted:
            continue
        out = os.path.join(args.out_dir, f"{name}.json")
        command = [sys.executable, "-m", f"benchmarks.{name}", *flags, "--chunk-sizes", args.chunk_sizes]
        command += ["--out", out]
        print(f"running {name} ...", file=sys.stderr, flush=True)
        started = time.perf_counter()
        try:
            done = subprocess.run(
                command, capture_output=True, text=True, timeout=args.timeout, cwd=os.path.dirname(HERE)
            )
        except subprocess.TimeoutExpired:
            summary[name] = {"error": f"timed out after {args.timeout} s"}
            continue
        if done.returncode != 0:
            summary[name] = {"error": (done.stderr.strip().splitlines() or ["failed"])[-1]}
            continue
        report = json.load(open(out))
        summary[name] = {"wall_s": time.perf_counter() - started, "file": os.path.relpath(out, os.path.dirname(HERE))}
        for key in ("traj_per_s", "shortfall_mean", "shortfall_p95", "seconds", "update_seconds"):
            if key in report:
                summary[name][key] = report[key]
    with open(os.path.join(args.out_dir, "summary.json"), "w") as handle:
        json.dump(summary, handle, indent=2)
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
