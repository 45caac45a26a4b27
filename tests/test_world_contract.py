"""The world contract as a world author meets it (ard_pp/env/base.py, docs/worlds.md): the optional
parts and their guards, the factory / entry-point contract and the one name a world has, the
regret floor's definition, the MPC's generic defaults, and the names that moved (deprecated)."""

import dataclasses
import importlib
import json
from dataclasses import dataclass

import numpy as np
import optax
import pytest

from ard_pp import mpc
from ard_pp.cli import main
from ard_pp.env import (
    DEFAULT_FIGURE_SIZE,
    DynamicsWorld,
    World,
    blind_spot_of,
    can_draw,
    can_rescore,
    describe,
    difficulty_of,
    figure_size_of,
    has_control_guesses,
    has_true_weights,
    highway,
    installed_worlds,
    make_world,
    plans_batches,
    plans_products,
    renders_itself,
    supports_difficulty,
    true_weight_vector,
)
from ard_pp.env.highway import HighwayWorld
from ard_pp.env.lavaland import EXACT, LavalandWorld
from ard_pp.plan import plan_trajectories
from tests.temporary_worlds import register_worlds


@dataclass(frozen=True)
class MinimalWorld:
    """Only the contract's required members (delegated to Lavaland): none of the optional parts."""

    inner: LavalandWorld = LavalandWorld()

    name = "minimal"
    features = property(lambda self: self.inner.features)
    violation_names = property(lambda self: self.inner.violation_names)
    task_dim = property(lambda self: self.inner.task_dim)
    horizon = property(lambda self: self.inner.horizon)
    control_dim = property(lambda self: self.inner.control_dim)
    state_dim = property(lambda self: self.inner.state_dim)
    extra_features = property(lambda self: self.inner.extra_features)
    task_fields = property(lambda self: self.inner.task_fields)
    default_planner = property(lambda self: self.inner.default_planner)
    planner_presets = property(lambda self: self.inner.planner_presets)
    true_weights = None
    reward_min = -80.0

    def with_feature(self, name):
        return MinimalWorld(self.inner.with_feature(name))

    def plan_chunk(self, planner, weights, tasks):
        return self.inner.plan_chunk(planner, weights, tasks)

    def check_tasks(self, tasks):
        self.inner.check_tasks(tasks)

    def initial_tasks(self):
        return self.inner.initial_tasks()

    def devel_tasks(self):
        return self.inner.devel_tasks()[:50]

    def deploy_tasks(self):
        return self.inner.deploy_tasks()[:50]


def test_a_world_with_only_the_required_members_works_and_every_guard_says_no():
    world = MinimalWorld()
    assert isinstance(world, World) and not isinstance(world, DynamicsWorld)
    assert not any(
        guard(world)
        for guard in (
            has_true_weights,
            supports_difficulty,
            can_draw,
            can_rescore,
            plans_batches,
            plans_products,
            renders_itself,
        )
    )
    assert figure_size_of(world) == DEFAULT_FIGURE_SIZE and blind_spot_of(world) is None
    with pytest.raises(ValueError, match="no difficulty score"):
        difficulty_of(world, world.devel_tasks())
    with pytest.raises(ValueError, match="no true weights"):
        true_weight_vector(world)
    row = describe(world)
    assert (row["difficulty"], row["can_draw"], row["can_rescore"], row["true_weights"]) == (False, False, False, None)
    tasks = world.initial_tasks()
    planned = plan_trajectories(np.ones((len(tasks), 4), np.float32), tasks, world=world)  # its default planner
    direct = plan_trajectories(np.ones((len(tasks), 4), np.float32), tasks, EXACT, LavalandWorld())
    np.testing.assert_array_equal(planned.features, direct.features)


def test_the_built_in_worlds_declare_their_optional_parts():
    road, grid = HighwayWorld(), LavalandWorld()
    for world in (road, grid):
        assert has_true_weights(world) and supports_difficulty(world) and can_draw(world) and can_rescore(world)
        assert not plans_batches(world) and not plans_products(world) and not renders_itself(world)
    assert isinstance(road, DynamicsWorld) and has_control_guesses(road)
    assert not isinstance(grid, DynamicsWorld)  # it plans exactly, with no dynamics for the MPC
    assert figure_size_of(road) == (11.0, 3.2) and blind_spot_of(road) == ("dist_objects", "cones")
    assert blind_spot_of(grid) == ("lava", "lava")
    assert blind_spot_of(LavalandWorld(features=("target", "dirt", "grass"))) is None  # not active: none
    # Difficulty points up: the highway scores environments whose objects start closer higher.
    near, far = np.array([[0.5, 0.5, -0.08, 0.5, 0.12, 0.5]]), np.array([[1.5, 1.5, -0.08, 1.5, 0.12, 1.5]])
    assert difficulty_of(road, near)[0] > difficulty_of(road, far)[0]


def test_with_feature_keeps_the_world_and_its_name():
    bounded = make_world("highway-bounded").with_feature("bias")
    assert bounded.name == "highway-bounded" and type(bounded).__name__ == "BoundedHighwayWorld"
    grid = LavalandWorld(horizon=8, name="lavaland-small").with_feature("near_lava")
    assert (grid.name, grid.horizon, grid.features[-1]) == ("lavaland-small", 8, "near_lava")


def test_a_plugin_world_is_found_and_listed_by_its_entry_point_name_and_one_naming_itself_otherwise_is_refused(
    tmp_path, monkeypatch, capsys
):
    register_worlds(
        tmp_path,
        {
            "lavaland-small": "tests.temporary_worlds:small_lavaland",  # a factory function, named right
            "lava-alias": "ard_pp.env.lavaland:LavalandWorld",  # a world that calls itself "lavaland"
        },
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert {"lavaland-small", "lava-alias"} <= set(installed_worlds())

    small = make_world("lavaland-small", ["target", "lava"])  # the factory gets features=
    assert (small.name, small.features, small.horizon) == ("lavaland-small", ("target", "lava"), 8)
    with pytest.raises(ValueError, match="'lava-alias' .* names itself 'lavaland'"):
        make_world("lava-alias")

    assert main(["worlds", "--json"]) == 0
    rows = {row["name"]: row for row in json.loads(capsys.readouterr().out)}
    assert "names itself 'lavaland'" in rows["lava-alias"]["error"]
    assert rows["lavaland-small"]["entry_point"] == "tests.temporary_worlds:small_lavaland"
    for name, row in rows.items():  # every world listed without an error can be made by the name shown
        if "error" not in row:
            assert make_world(name).name == name
    assert main(["worlds"]) == 0
    assert "lava-alias  (ard_pp.env.lavaland:LavalandWorld)\n  cannot load:" in capsys.readouterr().out


def test_reward_min_is_a_floor_on_a_whole_walks_return_under_the_true_weights():
    world = LavalandWorld()
    tasks = world.deploy_tasks()[:200]
    rng = np.random.default_rng(0)
    weights = rng.normal(0.0, 2.0, size=(len(tasks), 4)).astype(np.float32)
    weights[:50, 3] = -5.0  # half a hundred walks that seek lava: the worst returns there are
    returns = plan_trajectories(weights, tasks, EXACT, world).rewards(true_weight_vector(world))
    assert world.reward_min == -80.0 and returns.min() >= world.reward_min
    assert returns.min() < -20.0  # the floor is approached, not vacuous
    # The highway keeps the paper's convention: the worst one-step reward under w*.
    worst = sum(w * highway.WORST_STEP_FEATURES[f] for w, f in zip(highway.TRUE_WEIGHTS, highway.FEATURES))
    assert HighwayWorld().reward_min == pytest.approx(worst) == pytest.approx(-90.68, abs=0.01)


def test_the_mpc_has_generic_defaults_and_refuses_guesses_a_world_does_not_name():
    generic = mpc.PlannerConfig(optimizer=optax.adam(0.1))
    assert generic.initial_guesses == () and generic.keep_starts is None and not generic.warm_start
    assert not {"DEFAULT", "PAPER", "PRESETS", "SCREENED", "World"} & set(vars(mpc))

    @dataclass(frozen=True)
    class NoGuesses(HighwayWorld):
        control_guesses = None  # a dynamics world without named starts

    world = NoGuesses()
    assert not has_control_guesses(world)
    assert mpc.starting_sequences(world, generic).shape == (1, world.horizon, world.control_dim)
    with pytest.raises(ValueError, match="names none"):
        mpc.starting_sequences(world, highway.SCREENED)


@pytest.mark.parametrize(
    "module, name, moved",
    [
        ("ard_pp.plan", "PAPER", highway.PAPER),
        ("ard_pp.plan", "DEFAULT", highway.DEFAULT_PLANNER),
        ("ard_pp.plan", "PRESETS", highway.PRESETS),
        ("ard_pp.plan", "SCREENED_FAST", highway.SCREENED_FAST),
        ("ard_pp.plan", "PlannerConfig", mpc.PlannerConfig),
        ("ard_pp.plan", "build_solve_fn", mpc.build_solve_fn),
        ("ard_pp.mpc", "DEFAULT", highway.DEFAULT_PLANNER),
        ("ard_pp.mpc", "MULTISTART_7", highway.MULTISTART_7),
        ("ard_pp.mpc", "World", DynamicsWorld),
        ("ard_pp", "PAPER", highway.PAPER),
    ],
)
def test_moved_names_resolve_for_one_release_with_a_deprecation_warning(module, name, moved):
    with pytest.warns(DeprecationWarning, match="moved to|is ard_pp.env.base.DynamicsWorld"):
        assert getattr(importlib.import_module(module), name) is moved


def test_the_highway_default_planner_is_the_screened_preset_it_always_was():
    world = HighwayWorld()
    assert world.default_planner is highway.SCREENED and world.planner_presets is highway.PRESETS
    assert sorted(world.planner_presets) == sorted(
        ["paper", "multistart-4x50", "multistart-7x200", "screened-4x120", "screened-fast", "quick"]
    )
    assert dataclasses.replace(highway.SCREENED_FAST, name="x") == highway.SCREENED_FAST  # labels never recompile
