"""The studio page's vendored libraries (studio/static/vendor/) are exactly what npm installs from
studio/frontend's lock file (scripts/vendor-studio copies them; `make test` runs `npm ci` first)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FRONTEND = ROOT / "studio" / "frontend"
VENDOR = ROOT / "studio" / "static" / "vendor"
# vendored file -> its source in node_modules (as scripts/vendor-studio copies it)
COPIES = {
    "uPlot.esm.js": "uplot/dist/uPlot.esm.js",
    "uPlot.min.css": "uplot/dist/uPlot.min.css",
    "uPlot.LICENSE": "uplot/LICENSE",
}


def test_uplot_is_pinned_to_one_exact_version() -> None:
    wanted = json.loads((FRONTEND / "package.json").read_text())["dependencies"]["uplot"]
    assert re.fullmatch(r"\d+\.\d+\.\d+", wanted), f"uplot must be an exact version in package.json, got {wanted!r}"
    locked = json.loads((FRONTEND / "package-lock.json").read_text())["packages"]["node_modules/uplot"]
    assert locked["version"] == wanted
    assert locked["integrity"].startswith("sha512-")
    # The vendored file names its own version in its banner.
    assert f"(v{wanted})" in (VENDOR / "uPlot.esm.js").read_text()[:400]


@pytest.mark.parametrize("name", sorted(COPIES))
def test_the_committed_copy_equals_the_installed_file(name: str) -> None:
    source = FRONTEND / "node_modules" / COPIES[name]
    assert source.is_file(), f"{source} is missing: run `cd studio/frontend && npm ci` (make test does)"
    differs = f"{name} differs from {source}: run scripts/vendor-studio"
    assert (VENDOR / name).read_bytes() == source.read_bytes(), differs
