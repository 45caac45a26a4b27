"""The server's `WorldCatalog`: installed worlds shared by every session on them."""

from ard_pp.env import make_world
from ard_pp_service import worlds as catalog_module
from ard_pp_service.worlds import WorldCatalog


def test_sessions_on_the_same_world_share_one_instance_and_its_sets():
    catalog = WorldCatalog()
    first = catalog.resolve("lavaland")
    assert catalog.resolve("lavaland") is first and catalog.resolve("lavaland", ()) is first
    assert catalog.resolve("lavaland", tuple(first.features)) is first  # as a snapshot names them
    candidates = first.devel_tasks()
    assert catalog.resolve("lavaland").devel_tasks() is candidates  # made once, not per session
    augmented = catalog.resolve("lavaland", (*first.features, "near_lava"))
    assert augmented is not first and augmented.features[-1] == "near_lava"
    assert catalog.resolve("lavaland", tuple(augmented.features)) is augmented


def test_the_catalog_keeps_the_most_recently_used_worlds(monkeypatch):
    monkeypatch.setattr(catalog_module, "MAX_SHARED_WORLDS", 2)
    catalog = WorldCatalog()
    lava_features = tuple(make_world("lavaland").features)  # named in full: one entry each
    lavaland = catalog.resolve("lavaland", lava_features)
    highway = catalog.resolve("highway", tuple(make_world("highway").features))
    catalog.resolve("lavaland", lava_features)  # used again: the highway is now the oldest
    catalog.resolve("lavaland", ("target", "lava"))
    assert catalog.resolve("lavaland", lava_features) is lavaland
    assert catalog.resolve("highway", tuple(highway.features)) is not highway  # dropped, made again
