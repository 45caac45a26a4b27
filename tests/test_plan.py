"""The batched MPC planner (docs/highway.md, "The planner"): structure, batching, compilation, quality and bad input."""

import dataclasses
import logging
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ard_pp.env import base, highway
from ard_pp.env.highway import (
    INITIAL_TASKS,
    MULTISTART_4,
    MULTISTART_7,
    PAPER,
    PRESETS,
    SCREENED,
    SCREENED_FAST,
    TRUE_WEIGHTS,
    HighwayWorld,
)
from ard_pp.mpc import build_multistart_solve_fn, build_solve_fn, compiled_chunk_count, starting_sequences
from ard_pp.plan import chunk_plan, plan_trajectories


@pytest.fixture(scope="session")
def pairs(world):
    """Five varied (weights, task) pairs: w* and perturbed weights on initial and deploy tasks."""
    rng = np.random.default_rng(1)
    weights = TRUE_WEIGHTS * np.exp(rng.normal(scale=0.7, size=(5, 6))).astype(np.float32)
    tasks = np.concatenate([INITIAL_TASKS, world.deploy_tasks()[[5, 5000, 70000]]])
    return weights.astype(np.float32), tasks


@pytest.fixture(scope="session")
def batched(pairs):
    return plan_trajectories(*pairs, PAPER)


def test_result_shapes_and_types(batched):
    assert batched.controls.shape == (5, 10, 2)
    assert batched.states.shape == (5, 11, 4)
    assert batched.features.shape == (5, 6)
    assert set(batched.violations) == set(highway.VIOLATIONS)
    assert all(v.shape == (5,) and v.dtype == np.int32 for v in batched.violations.values())


def test_batched_planning_equals_one_at_a_time(pairs, batched):
    """One-at-a-time runs the bucket-1 program, the batch a vectorised one: they differ by an ulp here
    and there, and Adam's near-sign-sized steps can amplify that where a gradient is ~0 (pair 4 here:
    1e-7 in s_5 becomes 6e-3 in the re-planned steer). So: most pairs agree to float precision, and
    every pair to well under a percent of reward."""
    weights, tasks = pairs
    control_gaps = []
    for i in range(len(weights)):
        single = plan_trajectories(weights[i], tasks[i], PAPER)
        control_gaps.append(np.abs(single.controls[0] - batched.controls[i]).max())
        np.testing.assert_allclose(single.controls[0], batched.controls[i], atol=2e-2)
        np.testing.assert_allclose(single.rewards(weights[i]), batched.rewards(weights[i])[i], rtol=5e-3)
    assert np.sum(np.array(control_gaps) < 1e-5) >= 4, control_gaps


def test_outputs_are_consistent_with_the_world(world, pairs, batched):
    _, tasks = pairs
    np.testing.assert_allclose(highway.feature_sums(tasks, batched.controls), batched.features, rtol=1e-4, atol=1e-4)
    for i in range(len(tasks)):
        task = jnp.asarray(tasks[i])
        states = base.rollout(world, world.initial_state(task), jnp.asarray(batched.controls[i]))
        np.testing.assert_allclose(states, batched.states[i], atol=1e-5)
        counts = base.violation_counts(world, task, states, jnp.asarray(batched.controls[i]))
        np.testing.assert_array_equal(counts, [batched.violations[n][i] for n in highway.VIOLATIONS])


def test_second_half_is_a_fresh_solve_from_the_true_state(world, pairs, batched):
    """Model-predictive: the last 5 controls come from re-planning at s_5 (time 5), not the first plan."""
    weights, tasks = pairs
    solve = jax.jit(build_solve_fn(world, PAPER))
    init = jnp.full((10, 2), PAPER.init_control)
    i = 0
    first = solve(weights[i], tasks[i], world.initial_state(jnp.asarray(tasks[i])), 0.0, init)
    np.testing.assert_allclose(first[:5], batched.controls[i, :5], atol=2e-4)
    second = solve(weights[i], tasks[i], jnp.asarray(batched.states[i, 5]), 5.0, init)
    np.testing.assert_allclose(second[:5], batched.controls[i, 5:], atol=2e-4)


def test_planning_improves_on_zero_control_on_the_initial_tasks():
    tasks = INITIAL_TASKS
    result = plan_trajectories(np.tile(TRUE_WEIGHTS, (2, 1)), tasks, PAPER)
    zero = highway.feature_sums(tasks, np.zeros((2, 10, 2), np.float32)) @ TRUE_WEIGHTS
    planned = result.rewards(TRUE_WEIGHTS)
    assert np.all(planned > zero + 1.0), (planned, zero)


def test_repeated_batches_never_recompile(pairs):
    weights, tasks = pairs
    sizes = [1, 3, 16, 17, 40, 3]

    def run_all():
        for size in sizes:
            index = np.arange(size) % len(weights)
            plan_trajectories(weights[index], tasks[index], PAPER)

    run_all()
    compiled = compiled_chunk_count()
    run_all()
    run_all()
    assert compiled_chunk_count() == compiled


def test_equal_planners_under_other_names_compile_once(pairs):
    weights, tasks = pairs
    renamed = dataclasses.replace(PAPER, name="the paper's planner, renamed")
    assert renamed == PAPER and hash(renamed) == hash(PAPER)
    plan_trajectories(weights[:1], tasks[:1], PAPER)
    compiled = compiled_chunk_count()
    again = plan_trajectories(weights[:1], tasks[:1], renamed)
    assert compiled_chunk_count() == compiled
    np.testing.assert_array_equal(again.features, plan_trajectories(weights[:1], tasks[:1], PAPER).features)


@pytest.mark.parametrize("batch_size, pieces", [(1, 1), (5, 2), (16, 2), (500, 2), (3000, 2), (7, 8), (1000, 1)])
def test_chunk_plan_covers_every_row_once(batch_size, pieces):
    chunks = chunk_plan(batch_size, PAPER.chunk_sizes, pieces)
    covered = np.concatenate([np.arange(start, stop) for start, stop, _ in chunks])
    np.testing.assert_array_equal(covered, np.arange(batch_size))
    assert all(bucket in PAPER.chunk_sizes and stop - start <= bucket for start, stop, bucket in chunks)


def test_progress_reports_reach_the_total(pairs):
    seen = []
    plan_trajectories(*pairs, PAPER, progress=lambda done, total: seen.append((done, total)))
    assert seen[-1] == (5, 5)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


def plan_records(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == "ard_pp.plan" and r.levelno == logging.INFO]


def test_planning_logs_its_start_its_progress_and_its_time(caplog):
    """40 pairs in 5 chunks of 8 on one thread: a start line, a line each time another eighth of
    the batch is done (8, 16, 24, 32 of 40; the end has its own line), the total time; the
    progress callback still hears every chunk."""
    from ard_pp.env.lavaland import ExactPlanner, LavalandWorld
    from ard_pp.executors import LocalExecutor

    world = LavalandWorld()
    tasks = world.devel_tasks()[:40]
    seen = []
    caplog.set_level(logging.INFO, logger="ard_pp")
    plan_trajectories(
        np.ones((40, 4), np.float32),
        tasks,
        ExactPlanner(chunk_sizes=(1, 8)),
        world,
        progress=lambda done, total: seen.append(done),
        executor=LocalExecutor(num_threads=1),
    )
    lines = plan_records(caplog)
    assert lines[0] == "planning 40 pairs on lavaland in 5 chunks"
    assert lines[1:-1] == [f"planning 40 pairs on lavaland: {done}/40" for done in (8, 16, 24, 32)]
    assert re.fullmatch(r"planned 40 pairs on lavaland in \d+\.\d s", lines[-1]), lines[-1]
    assert seen == [8, 16, 24, 32, 40]


def test_a_planning_call_logs_at_most_ten_lines_however_many_chunks(caplog):
    from ard_pp.env.lavaland import ExactPlanner, LavalandWorld
    from ard_pp.plan import PROGRESS_STEPS

    world = LavalandWorld()
    tasks = world.devel_tasks()[:300]
    caplog.set_level(logging.INFO, logger="ard_pp")
    plan_trajectories(np.ones((300, 4), np.float32), tasks, ExactPlanner(chunk_sizes=(1,)), world)
    lines = plan_records(caplog)
    progress = [line for line in lines if line.startswith("planning 300 pairs on lavaland: ")]
    assert len(lines) <= 10 and len(progress) == PROGRESS_STEPS - 1, lines
    done = [int(line.rsplit(" ", 1)[1].split("/")[0]) for line in progress]
    assert done == sorted(done) and all(d < 300 for d in done)


def test_a_small_planning_call_logs_at_debug(caplog):
    """A slider's re-plan (one pair; the service plans one per release) keeps the INFO log quiet:
    its two lines are DEBUG; a batch from INFO_FROM_PAIRS pairs on logs at INFO."""
    from ard_pp.env.lavaland import LavalandWorld
    from ard_pp.plan import INFO_FROM_PAIRS

    world = LavalandWorld()
    tasks = world.devel_tasks()[:INFO_FROM_PAIRS]
    caplog.set_level(logging.DEBUG, logger="ard_pp")
    plan_trajectories(np.ones((1, 4), np.float32), tasks[:1], world=world)  # compiled here, if first: may be slow
    caplog.clear()
    plan_trajectories(np.ones((1, 4), np.float32), tasks[:1], world=world)
    levels = {r.levelno for r in caplog.records if r.name == "ard_pp.plan"}
    assert levels == {logging.DEBUG}, caplog.records
    caplog.clear()
    plan_trajectories(np.ones((INFO_FROM_PAIRS, 4), np.float32), tasks, world=world)
    assert {r.levelno for r in caplog.records if r.name == "ard_pp.plan"} == {logging.INFO}


def test_planning_logs_nothing_unless_asked(caplog):
    """Library loggers only: at the default WARNING level nothing of planning is emitted."""
    from ard_pp.env.lavaland import LavalandWorld

    world = LavalandWorld()
    caplog.set_level(logging.WARNING)
    plan_trajectories(np.ones((3, 4), np.float32), world.devel_tasks()[:3], world=world)
    assert not [r for r in caplog.records if r.name.startswith("ard_pp")]
    for name in ("ard_pp", "ard_pp.plan", "ard_pp.evidence", "ard_pp.acquire"):  # no handler, no level set
        assert not logging.getLogger(name).handlers and logging.getLogger(name).level == logging.NOTSET


@pytest.mark.parametrize(
    "weights, tasks, message",
    [
        (np.ones((2, 5)), np.zeros((2, 6)), "weights must have shape"),
        (np.ones((2, 6)), np.zeros((2, 7)), "tasks must have shape"),
        (np.ones((2, 6)), np.zeros((3, 6)), "batch sizes differ"),
        (np.full((1, 6), np.nan), np.zeros((1, 6)), "weights has 6 non-finite"),
        (np.ones((1, 6)), np.array([[0, 0, np.inf, 0, 0, 0]]), "tasks has 1 non-finite value.*column 2"),
        (np.ones((0, 6)), np.zeros((0, 6)), "empty"),
        (np.ones((2, 3, 6)), np.zeros((2, 6)), "weights must have shape"),
        ("heavy", np.zeros((1, 6)), "weights must be numeric"),
    ],
)
def test_bad_input_raises_a_clear_value_error(weights, tasks, message):
    with pytest.raises(ValueError, match=message):
        plan_trajectories(weights, tasks, PAPER)


def test_unknown_feature_names_are_rejected():
    from ard_pp.validation import weights_by_name

    world = highway.HighwayWorld()
    with pytest.raises(ValueError, match="unknown feature.*jerk"):
        weights_by_name(world, {**dict(zip(world.features, TRUE_WEIGHTS)), "jerk": 1.0})
    with pytest.raises(ValueError, match="missing weight"):
        weights_by_name(world, {"speed": 1.0})
    np.testing.assert_array_equal(weights_by_name(world, dict(zip(world.features, TRUE_WEIGHTS))), TRUE_WEIGHTS)


def test_planner_config_validation():

    with pytest.raises(ValueError, match="num_steps"):
        dataclasses.replace(PAPER, num_steps=0)
    with pytest.raises(ValueError, match="chunk_sizes"):
        dataclasses.replace(PAPER, chunk_sizes=(64, 16))
    with pytest.raises(ValueError, match="must divide the horizon"):
        plan_trajectories(TRUE_WEIGHTS, INITIAL_TASKS[0], dataclasses.replace(PAPER, replan_every=3))
    # num_threads is not part of the compiled identity
    assert dataclasses.replace(PAPER, num_threads=1) == PAPER


# The multi-start and screened tests plan with the presets themselves: compiling a planner (5-15 CPU s
# each bucket) hardly depends on its step counts, and the presets' programs are compiled for the
# option test below anyway (the default's bucket 16 also for tests/test_highway_pinned.py).
# MULTISTART_4: four starts, no screening; SCREENED (the default): successive halving with every kind
# of start and a warm re-plan with fewer steps.
MULTISTART = MULTISTART_4


def _rewards_of_each_start(world, config, weights, task, inits, num_steps):
    """Planned reward of solving from each start alone, one at a time."""
    single = jax.jit(build_solve_fn(world, config, num_steps))
    state = world.initial_state(task)
    rewards = []
    for init in inits:
        plan = single(weights, task, state, 0.0, init)
        rewards.append(float(base.rollout_reward(world, weights, task, state, plan)))
    return np.array(rewards)


def test_multistart_keeps_the_best_planned_candidate(world):
    solve = jax.jit(build_multistart_solve_fn(world, MULTISTART))
    task, weights = jnp.asarray(INITIAL_TASKS[1]), jnp.asarray(TRUE_WEIGHTS)
    inits = starting_sequences(world, MULTISTART)
    assert inits.shape == (4, 10, 2)
    best, rewards = solve(weights[None], task[None], world.initial_state(task)[None], 0.0, inits[None])
    expected = _rewards_of_each_start(world, MULTISTART, weights, task, inits, MULTISTART.num_steps)
    np.testing.assert_allclose(rewards[0], expected, rtol=1e-4, atol=1e-4)
    chosen = base.rollout_reward(world, weights, task, world.initial_state(task), best[0])
    assert float(chosen) == pytest.approx(float(rewards.max()), rel=1e-5)


def test_screening_continues_the_best_screened_starts(world):
    """Every start runs the screening steps; only the `keep_starts` best continue, and the best of
    those is returned."""
    solve = jax.jit(build_multistart_solve_fn(world, SCREENED))
    task, weights = jnp.asarray(INITIAL_TASKS[0]), jnp.asarray(TRUE_WEIGHTS)
    state = world.initial_state(task)
    inits = starting_sequences(world, SCREENED)
    assert inits.shape == (4, 10, 2)
    best, rewards = solve(weights[None], task[None], state[None], 0.0, inits[None])
    assert rewards.shape == (1, SCREENED.keep_starts)
    screen = jax.jit(build_solve_fn(world, SCREENED, SCREENED.screen_steps))
    screened = jnp.stack([screen(weights, task, state, 0.0, init) for init in inits])
    screened_rewards = np.array([float(base.rollout_reward(world, weights, task, state, p)) for p in screened])
    survivors = screened[np.argsort(-screened_rewards)[: SCREENED.keep_starts]]
    expected = _rewards_of_each_start(
        world, SCREENED, weights, task, survivors, SCREENED.num_steps - SCREENED.screen_steps
    )
    np.testing.assert_allclose(np.sort(rewards[0]), np.sort(expected), rtol=1e-4, atol=1e-4)
    assert float(base.rollout_reward(world, weights, task, state, best[0])) == pytest.approx(expected.max(), rel=1e-5)


def test_screening_that_keeps_every_start_still_runs_all_steps(world):
    """keep_starts >= the number of starts: screening keeps them all, and each gets num_steps in all."""
    keep_all = dataclasses.replace(SCREENED, keep_starts=10, name="test-keep-all")
    task, weights = jnp.asarray(INITIAL_TASKS[0]), jnp.asarray(TRUE_WEIGHTS)
    inits = starting_sequences(world, keep_all)
    _, rewards = jax.jit(build_multistart_solve_fn(world, keep_all))(
        weights[None], task[None], world.initial_state(task)[None], 0.0, inits[None]
    )
    assert rewards.shape == (1, len(inits))
    state = world.initial_state(task)
    screen = jax.jit(build_solve_fn(world, keep_all, keep_all.screen_steps))
    screened = jnp.stack([screen(weights, task, state, 0.0, init) for init in inits])
    expected = _rewards_of_each_start(
        world, keep_all, weights, task, screened, keep_all.num_steps - keep_all.screen_steps
    )
    np.testing.assert_allclose(np.sort(rewards[0]), np.sort(expected), rtol=1e-4, atol=1e-4)


# Two presets only in `make test-slow` (15-20 CPU s to compile each): they are the fast suite's
# planners with other step counts and starts (multistart-4x50's starts and selection; the default
# screened-4x120's screening, keep and warm re-plan), which run here and in the tests above.
SLOW_PRESETS = (MULTISTART_7, SCREENED_FAST)


@pytest.mark.parametrize(
    "config",
    [pytest.param(c, marks=pytest.mark.slow) if c in SLOW_PRESETS else c for c in PRESETS.values()],
    ids=lambda c: c.name,
)
def test_every_option_improves_on_zero_control(config, world):
    tasks = np.concatenate([INITIAL_TASKS, world.deploy_tasks()[[11, 40000]]])
    result = plan_trajectories(np.tile(TRUE_WEIGHTS, (len(tasks), 1)), tasks, config)
    zero = highway.feature_sums(tasks, np.zeros((len(tasks), 10, 2), np.float32)) @ TRUE_WEIGHTS
    assert np.all(result.rewards(TRUE_WEIGHTS) >= zero - 1e-4)


def test_more_starts_never_plan_worse_than_the_constant_start_alone(world):
    """The first solve keeps the best of its starts, so adding starts cannot lose planned reward."""
    solve_many = jax.jit(build_multistart_solve_fn(world, MULTISTART))
    tasks = jnp.asarray(np.concatenate([INITIAL_TASKS, world.deploy_tasks()[[11, 40000]]]))
    weights = jnp.tile(jnp.asarray(TRUE_WEIGHTS), (len(tasks), 1))
    states = jax.vmap(world.initial_state)(tasks)
    inits = jnp.broadcast_to(starting_sequences(world, MULTISTART), (len(tasks), 4, 10, 2))
    _, many = solve_many(weights, tasks, states, 0.0, inits)
    _, one = solve_many(weights, tasks, states, 0.0, inits[:, :1])
    assert np.all(np.asarray(many).max(axis=1) >= np.asarray(one)[:, 0] - 1e-5)


@pytest.mark.parametrize("config", [MULTISTART, SCREENED], ids=lambda c: c.name)
def test_multistart_batched_equals_one_at_a_time(config, world):
    tasks = np.concatenate([INITIAL_TASKS, world.deploy_tasks()[[11]]])
    weights = np.tile(TRUE_WEIGHTS, (3, 1))
    batched = plan_trajectories(weights, tasks, config)
    for i in range(3):
        single = plan_trajectories(weights[i], tasks[i], config)
        np.testing.assert_allclose(single.rewards(TRUE_WEIGHTS), batched.rewards(TRUE_WEIGHTS)[i], rtol=5e-3)


def test_unknown_control_guess_is_rejected():
    with pytest.raises(ValueError, match="unknown control guess"):
        plan_trajectories(TRUE_WEIGHTS, INITIAL_TASKS[0], dataclasses.replace(PAPER, initial_guesses=("teleport",)))


def test_sharding_over_four_host_devices_gives_the_same_plans(tmp_path):
    """With 4 host devices every chunk's batch axis is split over all 4; the plans must not change."""
    import subprocess
    import sys

    script = tmp_path / "devices.py"
    script.write_text(
        "import sys, numpy as np, jax\n"
        "from ard_pp.env.highway import HighwayWorld, PAPER, TRUE_WEIGHTS\n"
        "from ard_pp.executors import LocalExecutor, padded_rows\n"
        "from ard_pp.mpc import plan_chunk\n"
        "from ard_pp.plan import plan_trajectories\n"
        "assert jax.local_device_count() == 4, jax.local_devices()\n"
        "tasks = HighwayWorld().deploy_tasks()[::9000][:10]\n"
        "weights = np.tile(TRUE_WEIGHTS, (len(tasks), 1))\n"
        "executor = LocalExecutor()\n"
        "assert executor.shard_bucket(1) == 4 and executor.shard_bucket(16) == 16\n"
        "sharding = executor.sharding()\n"
        "out = plan_chunk(HighwayWorld(), PAPER, jax.device_put(padded_rows(weights, 0, 10, 16), sharding),\n"
        "                 jax.device_put(padded_rows(tasks, 0, 10, 16), sharding))\n"
        "assert len(out[0].sharding.device_set) == 4, out[0].sharding\n"
        "result = plan_trajectories(weights, tasks, PAPER, executor=executor)\n"
        "np.save(sys.argv[1], result.controls)\n"
    )
    out = tmp_path / "controls.npy"
    env = {**__import__("os").environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    subprocess.run([sys.executable, str(script), str(out)], check=True, env=env)
    tasks = HighwayWorld().deploy_tasks()[::9000][:10]
    local = plan_trajectories(np.tile(TRUE_WEIGHTS, (len(tasks), 1)), tasks, PAPER)
    np.testing.assert_allclose(np.load(out), local.controls, atol=2e-4)
