"""Lavaland against docs/lavaland.md: exact planning (brute force over all action sequences), batching,
the seeded generator, validation, violations, difficulty, the regret floor and pictures."""

import itertools

import jax.numpy as jnp
import numpy as np
import pytest

from ard_pp.env import World, make_world
from ard_pp.env import lavaland as lv
from ard_pp.env.lavaland import LavalandWorld
from ard_pp.plan import plan_trajectories

SMALL = LavalandWorld(features=lv.ALL_FEATURES, size=4, horizon=6)


def brute_force_best(world: LavalandWorld, weights: np.ndarray, task: np.ndarray) -> tuple[float, tuple]:
    """max over all 5^H action sequences of w·Φ (float64), and the first sequence reaching it."""
    size = world.size
    codes = task[: size * size].astype(int).reshape(size, size)
    phi = np.asarray(lv.cell_features(jnp.asarray(codes), world.features), dtype=np.float64)
    start = task[size * size :].astype(int)
    best, best_actions = -np.inf, None
    for actions in itertools.product(range(5), repeat=world.horizon):  # lexicographic = the tie order
        cell, total = start.copy(), np.zeros(len(world.features))
        for a in actions:
            cell = np.clip(cell + lv.MOVES[a], 0, size - 1)
            total += phi[cell[0], cell[1]]
        value = float(total @ weights)
        if value > best:
            best, best_actions = value, actions
    return best, best_actions


@pytest.fixture(scope="module")
def small_maps():
    return lv.generate_maps(np.arange(6), size=4, allow_lava=True)


def test_planner_is_exactly_optimal_with_ties(small_maps):
    # Weights on a grid of eighths: every sum is exact in float32, so returns tie exactly and the
    # planner must pick the lexicographically first optimal sequence, as brute force does.
    rng = np.random.default_rng(0)
    for task in small_maps[:4]:
        weights = rng.integers(0, 5, size=len(SMALL.features)).astype(np.float32) / 8
        plans = plan_trajectories(weights, task, world=SMALL)
        best, best_actions = brute_force_best(SMALL, weights.astype(np.float64), task)
        assert float(plans.features[0].astype(np.float64) @ weights) == best
        assert tuple(plans.controls[0, :, 0].astype(int)) == best_actions


def test_planner_matches_brute_force_for_random_weights(small_maps):
    rng = np.random.default_rng(1)
    for task in small_maps:
        weights = np.exp(rng.normal(size=len(SMALL.features))).astype(np.float32)
        plans = plan_trajectories(weights, task, world=SMALL)
        best, _ = brute_force_best(SMALL, weights.astype(np.float64), task)
        assert float(plans.features[0].astype(np.float64) @ weights) == pytest.approx(best, abs=1e-5)


def test_batched_equals_one_at_a_time_exactly():
    world = LavalandWorld()
    rng = np.random.default_rng(2)
    tasks = world.devel_tasks()[:40]
    weights = np.exp(rng.normal(scale=1.5, size=(40, 4))).astype(np.float32)
    batched = plan_trajectories(weights, tasks, world=world)
    for i in range(0, 40, 7):
        single = plan_trajectories(weights[i], tasks[i], world=world)
        np.testing.assert_array_equal(single.features[0], batched.features[i])
        np.testing.assert_array_equal(single.states[0], batched.states[i])
    assert np.all(batched.features == np.round(batched.features))  # integer counts


def test_walks_follow_the_rules_and_features_count_cells():
    world = LavalandWorld(features=lv.ALL_FEATURES)
    tasks = world.deploy_tasks()[:30]
    plans = plan_trajectories(np.tile([1.0, 0.1, 0.4, 4.0, 0.5], (30, 1)), tasks, world=world)
    steps = np.abs(np.diff(plans.states, axis=1)).sum(axis=2)
    assert np.all(steps <= 1)  # one 4-neighbour move or a stay per step
    np.testing.assert_array_equal(plans.states[:, 0], tasks[:, 100:])
    # -(dirt + grass + lava) counts the non-target steps; every step is one of the four terrains.
    terrain_steps = -plans.features[:, 1:4].sum(axis=1) + plans.features[:, 0]
    np.testing.assert_array_equal(terrain_steps, world.horizon)
    np.testing.assert_array_equal(plans.violations["lava"], -plans.features[:, 3])
    reached = plans.features[:, 0] > 0
    np.testing.assert_array_equal(plans.violations["missed_target"], (~reached).astype(int))
    np.testing.assert_array_equal(world.rescore(tasks, plans.controls), plans.features)


def test_a_lava_blind_reward_walks_through_lava_and_the_true_one_does_not():
    # Row 0: start, lava, target; the detour through row 1 costs two more dirt steps.
    codes = np.zeros((10, 10))
    codes[0, 1] = lv.LAVA
    codes[0, 2] = lv.TARGET
    task = np.concatenate([codes.reshape(-1), [0, 0]]).astype(np.float32)
    world = LavalandWorld()
    blind = plan_trajectories(np.array([1.0, 0.1, 0.4, 0.0], np.float32), task, world=world)
    true = plan_trajectories(np.array([1.0, 0.1, 0.4, 4.0], np.float32), task, world=world)
    assert blind.violations["lava"][0] == 1 and true.violations["lava"][0] == 0
    assert true.violations["missed_target"][0] == 0


def test_generator_is_seeded_and_follows_the_spec():
    world = LavalandWorld()
    np.testing.assert_array_equal(lv.generate_maps([5, 7]), lv.generate_maps([5, 7]))
    assert not np.array_equal(lv.generate_maps([5]), lv.generate_maps([6]))
    devel, deploy, initial = world.devel_tasks(), world.deploy_tasks(), world.initial_tasks()
    assert devel.shape == (20_000, 102) and deploy.shape == (5_000, 102) and initial.shape == (2, 102)
    for tasks in (devel, deploy, initial):
        world.check_tasks(tasks)
    assert not np.any(initial[:, :100] == lv.LAVA)
    assert np.mean(np.any(devel[:, :100] == lv.LAVA, axis=1)) > 0.6  # 0-3 lava rectangles
    assert np.all(np.sum(initial[:, :100] == lv.GRASS, axis=1) >= 3)  # a 2x2 grass patch at least (less the target)
    assert np.all(np.sum(devel[:, :100] == lv.TARGET, axis=1) == 1)
    # Disjoint seed ranges: no deploy map is a devel map.
    assert not set(map(bytes, deploy[:500])) & set(map(bytes, devel))
    # Made once a world and handed to every caller, so no caller may change them.
    assert world.devel_tasks() is devel and not devel.flags.writeable and not deploy.flags.writeable
    # The hash is the documented one (a world in another language must reproduce it).
    assert [int(x) for x in lv.hash32(np.array([0, 1, 2, 123456789], np.uint32))] == [
        0x0,
        0x688990C0,
        0xD1132181,
        0xA8F1DB88,
    ]
    expected = lv.hash32(lv.hash32(np.array([3 + 0x9E3779B9], np.uint32)) + np.arange(2, dtype=np.uint32))
    np.testing.assert_array_equal(lv.map_draws(np.array([3]), 2)[0], expected)


def test_invalid_maps_are_refused_with_the_reason():
    world = LavalandWorld()
    good = world.initial_tasks()[0]
    two_targets = good.copy()
    two_targets[np.argmax(good[:100] == lv.DIRT)] = lv.TARGET
    bad_code, off_grid, on_lava = good.copy(), good.copy(), good.copy()
    bad_code[0] = 7
    off_grid[100] = 10
    on_lava[int(good[100] * 10 + good[101])] = lv.LAVA
    for task, message in [
        (two_targets, "exactly one target"),
        (bad_code, "terrain codes"),
        (off_grid, "start"),
        (on_lava, "start is on lava"),
        (good[:50], "shape"),
    ]:
        with pytest.raises(ValueError, match=message):
            plan_trajectories(np.ones(4), task, world=world)


def test_difficulty_counts_lava_near_the_safe_path():
    codes = np.zeros((10, 10))
    codes[5, 0] = lv.TARGET
    codes[0, 3] = codes[9, 9] = lv.LAVA  # (0, 3): 3 from the path along column 0; (9, 9): far
    codes[2, 1] = lv.LAVA  # distance 1 from the path
    task = np.concatenate([codes.reshape(-1), [0, 0]])[None]
    assert lv.difficulty(task)[0] == 1.0
    walled = np.zeros((10, 10))
    walled[9, 9] = lv.TARGET
    walled[8, 8:] = walled[9, 8] = lv.LAVA
    assert lv.difficulty(np.concatenate([walled.reshape(-1), [0, 0]])[None])[0] == 3.0  # unreachable: all lava


def map_of(size: int, start: tuple[int, int], target: tuple[int, int], lava: list[tuple[int, int]]) -> np.ndarray:
    """A hand-made map (D,): dirt everywhere, lava and the target where given."""
    codes = np.zeros((size, size))
    for cell in lava:
        codes[cell] = lv.LAVA
    codes[target] = lv.TARGET
    return np.concatenate([codes.reshape(-1), start]).astype(np.float32)


def test_near_lava_counts_a_step_onto_lava_and_steps_next_to_it():
    # docs/lavaland.md: a cell is near lava when lava lies within Manhattan distance 1 of it, the
    # cell itself included, so an isolated lava cell is near lava like the cells beside it.
    task = map_of(4, (0, 0), (3, 3), [(0, 1)])
    phi = np.asarray(lv.cell_features(jnp.asarray(task[:16].reshape(4, 4).astype(int)), ("near_lava",)))[..., 0]
    expected = np.zeros((4, 4))
    expected[0, 0] = expected[0, 1] = expected[0, 2] = expected[1, 1] = -1  # the cell and its 4 neighbours
    np.testing.assert_array_equal(phi, expected)
    # A walk right onto the lava, right beside it, right, then down to the target.
    right, down = lv.ACTIONS.index("right"), lv.ACTIONS.index("down")
    controls = np.array([right, right, right, down, down, down], np.float32)[None, :, None]
    sums = SMALL.rescore(task[None], controls)[0]
    named = dict(zip(SMALL.features, sums.tolist()))
    assert named == {"target": 1.0, "dirt": -4.0, "grass": 0.0, "lava": -1.0, "near_lava": -2.0}


def test_difficulty_follows_the_first_shortest_safe_path_in_action_order():
    # From (0, 0) to (2, 2) six shortest paths avoid lava. The one used goes first in the action
    # order up, down, left, right at every step: down, down, right, right. Lava at (3, 0) and
    # (4, 0) is within 2 of it; (0, 4) is within 2 only of the path along row 0. The union of all
    # shortest paths would give 3, the path along row 0 gives 1, the path through (1, 1) gives 0.
    task = map_of(10, (0, 0), (2, 2), [(3, 0), (4, 0), (0, 4)])
    codes, start = lv._split(task[None], 10)
    path, reachable = lv.shortest_safe_path(codes, start)
    assert reachable[0] and {tuple(c) for c in np.argwhere(path[0])} == {(0, 0), (1, 0), (2, 0), (2, 1), (2, 2)}
    assert lv.difficulty(task)[0] == 2.0
    # The exact planner breaks ties by the same order: under w* it walks this very path here.
    walk = plan_trajectories(np.array([1.0, 0.1, 0.4, 4.0], np.float32), task, world=LavalandWorld()).states[0]
    assert [tuple(c) for c in walk[:5].astype(int)] == [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2)]


def test_difficulty_without_a_lava_free_path_counts_every_lava_cell():
    # The target walled in by lava (4-neighbour moves), and lava far from everything: no walk
    # reaches the target without stepping on lava, so every lava cell counts, the most any map
    # with this lava can score.
    walled_target = map_of(10, (0, 0), (9, 9), [(8, 9), (9, 8), (0, 5)])
    walled_start = map_of(10, (0, 0), (5, 5), [(0, 1), (1, 0), (9, 9)])
    reachable_variant = map_of(10, (0, 0), (9, 9), [(8, 9), (0, 5)])  # one wall cell fewer
    tasks = np.stack([walled_target, walled_start, reachable_variant])
    codes, start = lv._split(tasks, 10)
    assert lv.shortest_safe_path(codes, start)[1].tolist() == [False, False, True]
    np.testing.assert_array_equal(lv.difficulty(tasks), [3.0, 3.0, 1.0])


def test_javascript_lavaland_has_the_same_cell_features():
    """clients/node/lavaland.js scores every cell as this module does (all features, 50 maps)."""
    import json
    import os
    import shutil
    import subprocess

    if shutil.which("node") is None:
        pytest.skip("Node.js is not installed")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    tasks = lv.generate_maps(np.arange(50))
    script = (
        "const l = require(process.argv[1]);"
        "const tasks = JSON.parse(require('fs').readFileSync(0, 'utf8'));"
        "const names = [...l.FEATURES, ...l.EXTRA_FEATURES];"
        "console.log(JSON.stringify(tasks.map((t) => l.cellFeatures(t.slice(0, 100), names))));"
    )
    result = subprocess.run(
        ["node", "-e", script, os.path.join(root, "clients", "node", "lavaland.js")],
        input=json.dumps(tasks.astype(int).tolist()),
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    from_js = np.array(json.loads(result.stdout), np.float32)  # (50, 100, F)
    ours = np.stack(
        [np.asarray(lv.cell_features(jnp.asarray(t[:100].reshape(10, 10).astype(int)), lv.ALL_FEATURES)) for t in tasks]
    )
    np.testing.assert_array_equal(from_js, ours.reshape(50, 100, -1))
    assert (ours[..., lv.ALL_FEATURES.index("near_lava")] < 0).any()


def test_contract_values():
    world = make_world("lavaland")
    assert isinstance(world, World) and world.name == "lavaland"
    assert world.features == ("target", "dirt", "grass", "lava") and world.extra_features == ("near_lava",)
    assert world.task_dim == 102 and len(world.task_fields) == 102
    assert world.reward_min == -80.0
    assert world.with_feature("near_lava").features[-1] == "near_lava"
    with pytest.raises(ValueError, match="unknown feature"):
        LavalandWorld(features=("target", "mud"))
    assert hash(make_world("lavaland")) == hash(LavalandWorld())


def test_picture_shows_terrain_and_paths():
    import io

    import matplotlib.image as mpimg

    from ard_pp.render import render_environment_png

    world = LavalandWorld()
    task = world.devel_tasks()[3]
    plans = plan_trajectories(
        np.array([[1.0, 0.1, 0.4, 4.0], [1.0, 0.1, 0.4, 0.01]], np.float32), np.stack([task] * 2), world=world
    )
    png = render_environment_png(task, {"w*": plans.states[0], "proxy": plans.states[1]}, world=world)
    image = mpimg.imread(io.BytesIO(png), format="png")
    assert image.shape[0] > 300 and image.std() > 0.1


def test_planning_under_jit_compiles_once_per_bucket():
    world = LavalandWorld()
    tasks = world.devel_tasks()[:20]
    plan_trajectories(np.ones((20, 4), np.float32), tasks, world=world)
    before = lv.compiled_chunk_count()
    plan_trajectories(np.ones((13, 4), np.float32) * 2, tasks[:13], world=world)
    assert lv.compiled_chunk_count() == before
