"""The figure of README section "Does assisted reward design help?": the posterior's regret per
iteration for every experiment and mode, mean over seeds with its 95 % t band, one line per
acquisition, drawn from the same runs.json files as the table (complete runs only).

    python -m benchmarks.paper_claim_figure          # writes benchmarks/results/paper_claim.png
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ard_pp.figures import COLOURS, regret_series

from .paper_claim_table import EXPERIMENTS, HERE, METHODS, MODES, half_width

OUT = os.path.join(HERE, "results", "paper_claim.png")


def band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, low, high) over seeds per iteration; values (seeds, iterations). A single seed has no band."""
    mean = values.mean(axis=0)
    if len(values) < 2:
        return mean, mean, mean
    half = half_width(values)
    return mean, mean - half, mean + half


def draw(out: str = OUT) -> list[str]:
    """Draw the figure into `out`; returns the experiments drawn (those with a runs.json)."""
    recorded = []
    for label, folder in EXPERIMENTS:
        path = os.path.join(HERE, "results", folder, "runs.json")
        if os.path.exists(path):
            with open(path) as handle:
                recorded.append((label.replace("`", ""), json.load(handle)["runs"]))
    fig = Figure(figsize=(10, 2.9 * max(len(recorded), 1)))
    axes = fig.subplots(max(len(recorded), 1), len(MODES), squeeze=False, sharex=False)
    for row, (label, runs) in zip(axes, recorded):
        for ax, mode in zip(row, MODES):
            series = regret_series(runs, mode)
            for method in METHODS:
                if method not in series:
                    continue
                posterior = series[method][0]
                mean, low, high = band(posterior)
                steps = np.arange(posterior.shape[1])
                colour = COLOURS.get(method)
                ax.plot(steps, mean, "-o", ms=2.5, color=colour, label=f"{method} (n={len(posterior)})")
                ax.fill_between(steps, low, high, color=colour, alpha=0.18, lw=0)
            if not series:
                ax.text(0.5, 0.5, "no complete runs yet", ha="center", va="center", transform=ax.transAxes)
                ax.set_xticks([])
                ax.set_yticks([])
            ax.set_title(f"{label} · {mode}", fontsize=8.5)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.set_ylabel("relative regret", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            if series:
                ax.legend(fontsize=6.5, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("proposals answered", fontsize=8)
    fig.suptitle("Posterior regret on the deploy sample: mean and 95 % interval over seeds", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    return [label for label, _ in recorded]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=OUT)
    args = parser.parse_args()
    drawn = draw(args.out)
    print(f"wrote {args.out}: {len(drawn)} experiments")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
