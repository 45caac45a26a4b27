"""Names the command line checks before the scientific stack is imported (no JAX here)."""

from __future__ import annotations

from importlib.metadata import entry_points

# The one place that names the default world.
DEFAULT_WORLD = "highway"
# Worlds are found by name through this entry-point group.
ENTRY_POINT_GROUP = "ard_pp.worlds"
ACQUISITIONS = ("max_info", "random", "difficult", "violations")


def installed_world_names() -> list[str]:
    """The names of the installed worlds (built-ins included), sorted."""
    return sorted({point.name for point in entry_points(group=ENTRY_POINT_GROUP)})
