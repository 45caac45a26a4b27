"""Worlds registered for one test only, through a real entry point of the group `ard_pp.worlds`.

`register_worlds(folder, {...})` writes a minimal installed distribution (a `*.dist-info` folder
with METADATA and entry_points.txt) into `folder`; with `folder` on `sys.path` (in-process:
`monkeypatch.syspath_prepend`) or on PYTHONPATH (a subprocess), `importlib.metadata` finds the
entry points exactly as it finds a pip-installed plug-in's. Nothing is installed into the
environment. Also the factories and worlds those entry points name.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ard_pp.env.lavaland import LavalandWorld

GATE_VARIABLE = "ARD_TEST_PLANNING_GATE"


def register_worlds(folder: Path, worlds: dict[str, str], distribution: str = "ard-pp-test-worlds") -> Path:
    """Register `worlds` (entry-point name -> "module:attribute") from `folder`; returns `folder`."""
    info = folder / f"{distribution.replace('-', '_')}-0.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {distribution}\nVersion: 0.0\n")
    lines = ["[ard_pp.worlds]", *(f"{name} = {value}" for name, value in worlds.items())]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    return folder


def small_lavaland(features: tuple[str, ...] = ("target", "dirt", "grass", "lava")) -> LavalandWorld:
    """A factory as the contract has it (`features=` or nothing): Lavaland with an 8-step horizon
    on 10 x 10 maps, registered as "lavaland-small" and named so."""
    return LavalandWorld(features=features, horizon=8, name="lavaland-small")


@dataclass(frozen=True)
class GatedLavalandWorld(LavalandWorld):
    """Lavaland whose planning waits until the file named by $ARD_TEST_PLANNING_GATE exists (at
    most 120 s): a test holds a server's warm-up for as long as it needs to look at it."""

    name: str = "gated-lavaland"

    def plan_chunk(self, planner: Any, weights: Any, tasks: Any) -> Any:
        gate = os.environ.get(GATE_VARIABLE)
        deadline = time.monotonic() + 120
        while gate and not os.path.exists(gate) and time.monotonic() < deadline:
            time.sleep(0.05)
        return super().plan_chunk(planner, weights, tasks)
