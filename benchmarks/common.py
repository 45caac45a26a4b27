"""What every benchmark script does with its report: write it to --out, print JSON or a table."""

from __future__ import annotations

import json
from collections.abc import Callable


def emit(report: dict, out: str | None, as_json: bool, table: Callable[[], None]) -> None:
    """Write `report` as JSON to `out` (when given), then print it as JSON or call `table`."""
    text = json.dumps(report, indent=2, default=float)
    if out:
        with open(out, "w") as handle:
            handle.write(text + "\n")
    if as_json:
        print(text)
    else:
        table()
