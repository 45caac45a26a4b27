"""The README's highway deployment table, generated from benchmarks/results/bench_deploy_mpc.json.

Per objective: the share of deploy environments where the planned value is no worse than the best
of the S sample-optimal plans, where the gradient ascent improved on it, the median gain (absolute
and relative to the best-of-samples value's magnitude), the share of plans with a violation, and
the time per environment against the risk-neutral plan of w̄.

    python -m benchmarks.deploy_mpc_table            # print the block
    python -m benchmarks.deploy_mpc_table --check    # exit 1 if the README's block differs
    python -m benchmarks.deploy_mpc_table --write    # replace the README's block
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

from . import readme_block

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results", "bench_deploy_mpc.json")
SCRIPT = "benchmarks/deploy_mpc_table.py"
BEGIN, END = readme_block.markers("deploy-mpc-table", SCRIPT)
LABELS = {
    "worst_case": "`worst_case`",
    "soft_worst_case": "`soft_worst_case` (τ 1)",
    "broil": "`broil` (λ 0.5, α 0.1)",
    "mean": "`mean`",
    "worst_case_stepwise": "`worst_case_stepwise`",
}


def load(path: str = RESULTS) -> dict[str, Any]:
    with open(path) as handle:
        results: dict[str, Any] = json.load(handle)
    return results


def table(results: dict[str, Any] | None = None) -> str:
    """The README block (markers included) for `results` (the recorded file when None)."""
    results = load() if results is None else results
    quality, timing = results["quality"], results["timing"]
    sizes = list(timing["seconds_per_environment"])
    per_size = timing["seconds_per_environment"]

    def ms(name: str, clock: str = "wall") -> str:
        return " / ".join(f"{1e3 * per_size[size][clock][name]:.0f}" for size in sizes)

    lines = [
        BEGIN,
        f"{results['tasks']} deploy environments, S = {results['samples']} posterior samples, planner "
        f"`{results['planner']}`; {results['machine'].get('cpu_count', '?')}-core shared CPU machine, no GPU, "
        f"{results['date']}, load average {results['load_average_before'][0]:.0f} → "
        f"{results['load_average_after'][0]:.0f} (other work shared the cores: compare times within the table).",
        "",
        f"| objective | planned ≥ best of S | ascent improved | gain: median (relative) | with a violation: planned / "
        f"best of S | ms per environment (wall), S = {' / '.join(sizes)} |",
        "|---|---|---|---|---|---|",
    ]
    for name, label in LABELS.items():
        row = quality.get(name)
        if row is None:
            continue
        lines.append(
            f"| {label} | {100 * row['no_worse']:.0f} % | {100 * row['ascent_improved']:.0f} % | "
            f"{row['gain_median']:.3g} ({100 * row['relative_gain_median']:.0f} %) | "
            f"{100 * row['violations_planned']['any_share']:.0f} % / "
            f"{100 * row['violations_best_of_samples']['any_share']:.0f} % | {ms(name)} |"
        )
    neutral = quality["risk_neutral"]
    lines += [
        "",
        f"Risk-neutral (one MPC plan of w̄): {ms('risk_neutral')} ms per environment, "
        f"{100 * neutral['any_share']:.0f} % with a violation; the best of the S sample-optimal plans alone: "
        f"{ms('best_of_samples')} ms; `worst_case` in CPU time (all threads) {ms('worst_case', 'cpu')} ms, "
        f"risk-neutral {ms('risk_neutral', 'cpu')} ms (medians of {timing['rounds']} rounds over "
        f"{timing['tasks']} environments, after a warm-up, in one process).",
        END,
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(readme_block.main(BEGIN, END, table, __doc__.splitlines()[0], SCRIPT))
