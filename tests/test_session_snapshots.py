"""A restarted server restores each session from its latest snapshot; the restored state is the one
a replay of the stored updates gives (real SQLite file, the real SessionManager)."""

import asyncio
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ard_pp import design
from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.schemas import SessionSpec, UpdateSpec
from ard_pp_service.sessions import SessionManager
from ard_pp_service.storage import Storage

TRUE = {"target": 1.0, "dirt": 0.1, "grass": 0.4, "lava": 4.0}
# What the manager stores as an update's reply: an UpdateBeliefResponse (it reads back the
# environments a stored reply names).
REPLY = pb.UpdateBeliefResponse().SerializeToString()


def manager_on(path) -> SessionManager:
    return SessionManager(Storage(str(path)), ThreadPoolExecutor(2))


def test_a_restart_restores_the_snapshot_and_it_equals_a_replay(tmp_path):
    spec = SessionSpec(world="lavaland", num_normalisers=60, num_particles=400, rejuvenation_steps=2, mode="joint")

    async def build():
        manager = manager_on(tmp_path / "ard.sqlite")
        live = await manager.create("", spec)
        tasks = [tuple(map(float, t)) for t in live.state.world.initial_tasks()]
        for i, task in enumerate(tasks):
            update = UpdateSpec(proxy={**TRUE, "lava": 0.01}, tasks=(task,))
            await manager.update("", live.session_id, update, f"u{i}", None, lambda *a: REPLY)
        # Feature augmentation too: the snapshot must carry the grown world.
        update = UpdateSpec(proxy={**TRUE, "near_lava": 0.5}, tasks=(tasks[0],), add_feature="near_lava")
        await manager.update("", live.session_id, update, "u-aug", None, lambda *a: REPLY)
        return live.session_id, live.state

    session_id, acknowledged = asyncio.run(build())

    async def restore():
        manager = manager_on(tmp_path / "ard.sqlite")
        live = await manager.get("", session_id)
        replayed = await manager._run(manager._replay, live)
        restored = await manager.materialise(live)
        return restored, replayed

    restored, replayed = asyncio.run(restore())
    assert restored is not replayed and restored.version == replayed.version == 3
    assert restored.world.features == replayed.world.features == acknowledged.world.features
    for state in (restored, replayed):
        np.testing.assert_array_equal(state.posterior.log_reward_weights, acknowledged.posterior.log_reward_weights)
        expected = acknowledged.posterior.log_importance_weights
        np.testing.assert_array_equal(state.posterior.log_importance_weights, expected)
        keys = sorted(state.evidence.normaliser_features)
        assert keys == sorted(acknowledged.evidence.normaliser_features)
        for key in keys:
            np.testing.assert_array_equal(
                state.evidence.normaliser_features[key], acknowledged.evidence.normaliser_features[key]
            )
    one, two = (design.propose(s, "max_info", seed=5) for s in (restored, replayed))
    np.testing.assert_array_equal(one.tasks, two.tasks)
    np.testing.assert_array_equal(one.scores, two.scores)


def test_states_beyond_the_bound_are_dropped_and_come_back(tmp_path):
    spec = SessionSpec(world="lavaland", num_normalisers=30, num_particles=200, rejuvenation_steps=1)

    async def run():
        manager = manager_on(tmp_path / "ard.sqlite")
        manager.max_states = 2
        sessions = []
        for _ in range(3):
            live = await manager.create("", spec)
            task = tuple(map(float, live.state.world.initial_tasks()[0]))
            await manager.update("", live.session_id, UpdateSpec(proxy=TRUE, tasks=(task,)), "", None, lambda *a: b"")
            sessions.append(live)
        kept = [live.state is not None for live in sessions]
        state = await manager.materialise(sessions[0])  # back from its snapshot
        return kept, state.version

    kept, version = asyncio.run(run())
    assert kept == [False, True, True] and version == 1


def test_a_sessions_planner_preset_is_stored_by_name_and_comes_back_as_the_same_object():
    """Planner settings hold optax closures (not picklable): a snapshot names the session's preset."""
    from ard_pp.env import make_world
    from ard_pp.env.highway import PRESETS
    from ard_pp_service.configs import design_config
    from ard_pp_service.snapshots import state_from_bytes, state_to_bytes

    resolved = []

    def resolve(name, features):
        resolved.append(name)
        return make_world(name, features)

    for planner in ("quick", "paper", ""):
        spec = SessionSpec(world="highway", planner=planner, num_normalisers=30)
        state = design.start_session(design_config(spec, spec.make_world()), seed=0)  # nothing planned yet
        restored = state_from_bytes(state_to_bytes(state), resolve, version=0)
        expected = PRESETS[planner or "screened-4x120"]
        assert restored is not None and restored.config.planner is expected and restored.evidence.planner is expected
    assert set(resolved) == {"highway"}


def test_a_session_stored_before_sessions_had_a_planner_loads_with_the_worlds_default(tmp_path):
    from ard_pp.env.highway import DEFAULT_PLANNER

    spec = SessionSpec(world="highway", num_normalisers=30, num_particles=200)
    stored = spec.model_dump(mode="json")
    assert stored.pop("planner") == "screened-4x120"  # the default, filled in by name
    storage = Storage(str(tmp_path / "ard.sqlite"))
    storage.create_session("old", "", stored, "2026-01-01T00:00:00Z", [("env-0", [0.0] * 6)])

    async def load():
        manager = SessionManager(storage, ThreadPoolExecutor(1))
        live = await manager.get("", "old")
        return live.spec, await manager.materialise(live)  # no updates: a replay of none

    loaded, state = asyncio.run(load())
    assert loaded.planner == "screened-4x120" and state.config.planner is DEFAULT_PLANNER
