"""How fast the command line answers: `ard --help`, `--version`, `ard serve --help`, `ard world serve
--help` (each a fresh process, median of --repeats), beside `python -c pass` as the floor.

    python -m benchmarks.bench_cli --json --out benchmarks/results/bench_cli.json
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time

import numpy as np

from .common import emit, provenance

COMMANDS = {
    "python -c pass": [sys.executable, "-c", "pass"],
    "ard --help": ["ard", "--help"],
    "ard --version": ["ard", "--version"],
    "ard serve --help": ["ard", "serve", "--help"],
    "ard world serve --help": ["ard", "world", "serve", "--help"],
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument("--repeats", type=int, default=10, help="runs per command")
    parser.add_argument("--out", default=None, help="also write the JSON here")
    args = parser.parse_args()
    ard = shutil.which("ard") or os.path.join(os.path.dirname(sys.executable), "ard")
    seconds = {}
    for name, command in COMMANDS.items():
        command = [ard if part == "ard" else part for part in command]
        times = []
        for _ in range(args.repeats):
            started = time.perf_counter()
            subprocess.run(command, capture_output=True, check=True)
            times.append(time.perf_counter() - started)
        seconds[name] = float(np.median(times))
    report = {
        "benchmark": "cli",
        "median_seconds": seconds,
        "repeats": args.repeats,
        "target_help_seconds": 0.5,
        **provenance(),
    }
    emit(report, args.out, args.json, lambda: [print(f"{k:24s} {v * 1000:6.0f} ms") for k, v in seconds.items()])
    return 0


if __name__ == "__main__":
    sys.exit(main())
