"""`ard studio report STUDY`: the study's analysis figure and its numbers, from the export.

    ard studio report STUDY [--home DIR] [--service HOST:PORT] [--out DIR] [--input STUDY.json]

Left: the proxies' violations on the deploy sample (mean count per trajectory, all violations
summed) per round and acquisition, mean and 95 % t-interval over participants. Right: the
normalised rating score per acquisition: each rating r mapped to (r - 1) / 6, averaged per
participant and acquisition (over statements and rounds), then mean and 95 % t-interval over
participants. Writes OUT/STUDY.png and OUT/STUDY-summary.json (the plotted numbers). With
``--input`` it reads an export's JSON instead of exporting again.
"""

from __future__ import annotations

import json
import logging
import math
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import grpc

from ard_pp_studio.export import export_study, parser
from ard_pp_studio.studies import RATING_MAX, RATING_MIN

logger = logging.getLogger(__name__)

INTERVAL = 0.95


def mean_interval(values: Sequence[float]) -> dict[str, float | int]:
    """Mean and the t-interval of probability INTERVAL over ``values`` (NaNs dropped); with one value
    the interval is that value, with none everything is NaN."""
    from scipy import stats

    finite = [v for v in values if math.isfinite(v)]
    n = len(finite)
    if n == 0:
        return {"mean": math.nan, "low": math.nan, "high": math.nan, "n": 0}
    mean = sum(finite) / n
    if n == 1:
        return {"mean": mean, "low": mean, "high": mean, "n": 1}
    sd = math.sqrt(sum((v - mean) ** 2 for v in finite) / (n - 1))
    half = float(stats.t.ppf(0.5 + INTERVAL / 2, n - 1)) * sd / math.sqrt(n)
    return {"mean": mean, "low": mean - half, "high": mean + half, "n": n}


def normalised(rating: float) -> float:
    """A 1-7 rating on [0, 1]."""
    return (rating - RATING_MIN) / (RATING_MAX - RATING_MIN)


def _number(value: Any) -> float | None:
    """A cell as a finite float, or None (empty: null in JSON, NaN in a fresh export)."""
    if value is None or not math.isfinite(float(value)):
        return None
    return float(value)


def summarise(document: dict[str, Any]) -> dict[str, Any]:
    """The plotted numbers of an export document (`export.write`'s JSON)."""
    rows: list[dict[str, Any]] = document["rows"]
    acquisitions: list[str] = list(document["study"]["acquisitions"])
    rating_columns = [c for c in document["columns"] if c.startswith("rating_") and c != "rating_seconds"]
    violations: dict[tuple[str, int], dict[str, float]] = defaultdict(dict)
    ratings: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for row in rows:
        value = _number(row.get("violations_total"))
        if value is not None:
            violations[(row["acquisition"], int(row["round"]))][row["participant"]] = value
        for column in rating_columns:
            rating = _number(row.get(column))
            if rating is not None:
                ratings[row["acquisition"]][row["participant"]].append(normalised(rating))
    rounds = sorted({r for _, r in violations})
    return {
        "study": document["study"],
        "interval": INTERVAL,
        "violations": [
            {"acquisition": a, "round": r, **mean_interval(list(violations[(a, r)].values()))}
            for a in acquisitions
            for r in rounds
            if (a, r) in violations
        ],
        "rating_score": [
            {
                "acquisition": a,
                **mean_interval([sum(v) / len(v) for v in ratings[a].values() if v]),
            }
            for a in acquisitions
        ],
    }


def figure(summary: dict[str, Any]) -> Any:
    """The analysis figure (a matplotlib Figure; no pyplot state)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4), layout="constrained")
    left, right = fig.subplots(1, 2)
    acquisitions = [r["acquisition"] for r in summary["rating_score"]]
    for k, a in enumerate(acquisitions):
        points = [p for p in summary["violations"] if p["acquisition"] == a]
        # Side by side around each round, so equal values of two acquisitions stay visible.
        x = [p["round"] + 0.08 * (k - (len(acquisitions) - 1) / 2) for p in points]
        mean = [p["mean"] for p in points]
        # Counts are never negative: the bars are drawn from 0 up (the summary keeps the interval as is).
        below = [m - max(p["low"], 0.0) if math.isfinite(p["low"]) else 0.0 for m, p in zip(mean, points)]
        above = [p["high"] - m if math.isfinite(p["high"]) else 0.0 for m, p in zip(mean, points)]
        left.errorbar(x, mean, yerr=[below, above], marker="o", capsize=4, label=a)
    left.set_xlabel("round (0: the initial environment)")
    left.set_ylabel("violations on deploy (per trajectory)")
    left.set_title("Proxies' violations on the deploy sample")
    left.legend(title="acquisition")
    rounds = sorted({p["round"] for p in summary["violations"]})
    left.set_xticks(rounds)
    scores = summary["rating_score"]
    means = [s["mean"] for s in scores]
    # Scores lie in [0, 1]: the error bars are drawn within it (few participants give wide t-intervals).
    errors = [
        [s["mean"] - max(s["low"], 0.0) if math.isfinite(s["low"]) else 0.0 for s in scores],
        [min(s["high"], 1.0) - s["mean"] if math.isfinite(s["high"]) else 0.0 for s in scores],
    ]
    right.bar(acquisitions, means, yerr=errors, capsize=6, color=["C0", "C1", "C2"][: len(acquisitions)])
    right.set_ylim(0, 1)
    right.set_ylabel("normalised rating score, (r - 1) / 6")
    right.set_title("Ratings per acquisition")
    fig.suptitle(f"Study {summary['study']['name']!r}: mean and {int(INTERVAL * 100)} % interval over participants")
    return fig


def write(summary: dict[str, Any], out: Path, name: str) -> tuple[Path, Path]:
    """OUT/NAME.png and OUT/NAME-summary.json; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    png, data = out / f"{name}.png", out / f"{name}-summary.json"
    figure(summary).savefig(png, dpi=120)
    clean = json.loads(json.dumps(summary), parse_constant=lambda _: None)  # NaN -> null
    data.write_text(json.dumps(clean, indent=1) + "\n")
    return png, data


def main(argv: list[str] | None = None) -> int:
    """`ard studio report`; the exit status."""
    p = parser("ard studio report", "A study's analysis figure (PNG) and its numbers (JSON).")
    p.add_argument("--input", default=None, help="an export's JSON (default: export the study now)")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        if args.input:
            document = json.loads(Path(args.input).read_text())
            name = Path(args.input).stem
        else:
            export, name = export_study(args)
            document = {"study": export.study, "columns": export.columns, "rows": export.rows}
    except (ValueError, RuntimeError) as error:
        logger.error("%s", error)
        return 1
    except grpc.RpcError as error:
        logger.error("the service refused or failed: %s %s", error.code().name, error.details())
        return 1
    png, data = write(summarise(document), Path(args.out), name)
    sys.stdout.write(f"{png} {data}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
