"""The README's inference table, generated from benchmarks/results/bench_inference_quick.json.

Per backend and checkpoint: the worst (over the repeats) max error of the posterior mean over the
features in reference sd, and the median wall time in seconds; bold when within 0.1 sd in every
repeat. Below the table: the reference's quality, the headline ratio against the original
random-walk MH, and the belief-update times.

    python -m benchmarks.inference_table            # print the block
    python -m benchmarks.inference_table --check    # exit 1 if the README's block differs
    python -m benchmarks.inference_table --write    # replace the README's block
"""

from __future__ import annotations

import json
import os
import sys

from . import readme_block

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results", "bench_inference_quick.json")
SCRIPT = "benchmarks/inference_table.py"
BEGIN, END = readme_block.markers("inference-table", SCRIPT)
DEFAULT = "smc (default)"
# (backend key in the results, label), in the README's order
LABELS = (
    ("smc (default)", "SMC (default)"),
    ("smc-rmh", "SMC-RMH"),
    ("smc-imh", "SMC-IMH (Student-t)"),
    ("smc-hmc", "SMC-HMC"),
    ("nuts", "NUTS"),
    ("rwm-original", "RWM (original)"),
    ("sir", "SIR"),
    ("sir+rejuvenation", "SIR + rejuvenation"),
    ("sir+rmh-rejuvenation", "SIR + RMH rejuvenation"),
    ("sir sequential", "SIR, sequential"),
    ("sir+rejuvenation sequential", "SIR + rejuvenation, sequential"),
)
ACCURACY_SD = 0.1


def seconds(value: float) -> str:
    return f"{value:.2f}" if value < 10 else f"{value:.1f}"


def cell(row: dict | None) -> str:
    if row is None:
        return "–"
    if "error" in row:
        return "failed"
    text = f"{row['max_mean_error_sd']:.2f} / {seconds(row['seconds'])}"
    return f"**{text}**" if max(row["max_mean_error_sd_each_repeat"]) < ACCURACY_SD else text


def joined(values: list[str]) -> str:
    return " / ".join(values)


def table(results: dict | None = None) -> str:
    if results is None:
        with open(RESULTS) as handle:
            results = json.load(handle)
    rows = results["rows"]
    checkpoints = sorted({r["observations"] for r in rows})
    by_key = {(r["observations"], r["backend"]): r for r in rows}
    lines = [
        BEGIN,
        f"Recorded {results['date']}, {results['machine']['cpu_count']}-core CPU ({results['machine']['device']}), "
        f"jax {results['versions']['jax']}, {results['repeats']} repeats, planner `{results['planner']}`, "
        f"K = {results['num_normalisers']}.",
        "",
        "| backend | " + " | ".join(f"{n} obs: error / s" for n in checkpoints) + " |",
        "|---|" + "---|" * len(checkpoints),
    ]
    for key, label in LABELS:
        name = f"**{label}**" if key == DEFAULT else label
        lines.append(f"| {name} | " + " | ".join(cell(by_key.get((n, key))) for n in checkpoints) + " |")
    references = [by_key[(n, "reference")] for n in checkpoints if (n, "reference") in by_key]
    if references:
        nuts = [r["nuts_cross_check"] for r in references]
        lines += [
            "",
            f"Reference after {joined([str(n) for n in checkpoints])} observations: weight ESS "
            f"{joined([f'{r["weight_ess"]:,.0f}' for r in references])}, Pareto k̂ "
            f"{joined([f'{r["pareto_khat"]:.2f}' for r in references])}; NUTS cross-check "
            f"({joined([f'{c["chains"]} × {c["draws_per_chain"]}' for c in nuts])} draws) R-hat "
            f"{joined([f'{c["max_rhat"]:.3f}' for c in nuts])}, "
            f"{joined([f'{c["max_mean_difference_sd"]:.2f}' for c in nuts])} sd from the importance sample.",
        ]
    ratios = results.get("accurate_vs_rwm", {})
    fastest = [ratios.get(str(n), {}) for n in checkpoints]
    if fastest and all(r.get("fastest_accurate") for r in fastest):
        lines += [
            "",
            "Fastest SMC/NUTS run within 0.1 sd vs the original RWM: "
            + joined([f"`{r['fastest_accurate']}` {1 / r['speedup_vs_rwm']:.2f}×" for r in fastest])
            + " the RWM's time (RWM itself "
            + joined(["within" if r["rwm_original_accurate"] else "not within" for r in fastest])
            + " 0.1 sd).",
        ]
    updates = results.get("update_seconds", {})
    if updates:
        lines += [
            "",
            "Belief update with a new observation (normaliser planning included): "
            + ", ".join(
                f"{dict(LABELS).get(name, name)} {u['seconds']:.2f} s (planning {u['planning_seconds']:.2f} s)"
                for name, u in updates.items()
            )
            + ".",
        ]
    return "\n".join(lines + [END])


if __name__ == "__main__":
    sys.exit(readme_block.main(BEGIN, END, table, __doc__.splitlines()[0], SCRIPT))
