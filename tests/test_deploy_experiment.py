"""benchmarks/deploy_experiment.py at tiny sizes (one seed, one proposal), its goal test, and the
exact Lavaland search on weights whose scales span e^±15 (which the benchmark's posteriors have)."""

import json

import numpy as np
import pytest

from ard_pp.deploy import DeployObjective, best_of_samples, plan_deployment
from ard_pp.env import make_world
from ard_pp.env.lavaland import DEPLOY_SEED_BASE, generate_maps
from benchmarks import deploy_experiment, deploy_table


@pytest.mark.slow  # ~30 s of CPU here, nearly all compiling SIR and the planners afresh; `make test-slow`
def test_the_benchmark_deploys_every_method_and_resumes(tmp_path):
    sizes = ["--preset", "tiny", "--samples", "4", "--risky", "2", "--free", "1"]
    arguments = ["--seeds", "1", "--acquisitions", "random", "--proposals", "0,1", *sizes, "--out", str(tmp_path)]
    names = {m.name for m in deploy_experiment.METHODS}
    designer = {name for name in names if name.endswith("_designer")}
    # First without the designer baseline's methods, then resumed with all: only those are added.
    assert deploy_experiment.main([*arguments, "--methods", ",".join(sorted(names - designer))]) == 0
    first = json.loads((tmp_path / "deployed.json").read_text())
    assert deploy_experiment.main(arguments) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    deployed = json.loads((tmp_path / "deployed.json").read_text())
    assert sorted(deployed["snapshots"]) == ["seed0/initial", "seed0/random/1"]
    assert deployed["configuration"]["methods"] == [m.name for m in deploy_experiment.METHODS]
    for key, snapshot in deployed["snapshots"].items():
        for set_name, rows in first["snapshots"][key]["sets"].items():
            assert set(rows) == names - designer
            assert all(snapshot["sets"][set_name][name] == row for name, row in rows.items())
        assert len(snapshot["designer_features"]) == 4
        assert set(snapshot["sets"]) == {"risky", "free"}
        for set_name, count in (("risky", 2), ("free", 1)):
            rows = snapshot["sets"][set_name]
            assert set(rows) == names
            for row in rows.values():
                assert len(row["violated"]) == count and set(row["violated"]) <= {0.0, 1.0}
                assert all(-1e-6 <= r <= 1 for r in row["regret"])
        # BROIL at λ = 1 is the mean objective; CVaR never exceeds the mean.
        risky = snapshot["sets"]["risky"]
        assert risky["broil_1.00"] == risky["mean"]
        assert all(c <= m + 1e-9 for row in risky.values() for c, m in zip(row["cvar_r"], row["mean_r"]))
    # No lava on the lava-free maps, whatever the method.
    assert all(v == 0.0 for s in deployed["snapshots"].values() for row in s["sets"]["free"].values()
               for v in row["violated"])  # fmt: skip
    assert set(results["cells"]) == {"random/0", "random/1"}
    assert (tmp_path / "frontier.png").stat().st_size > 10_000
    assert "| 1 | random | worst_case |" in (tmp_path / "results.md").read_text()
    assert deploy_table.BEGIN in deploy_table.table(results)
    # Resumed: nothing is deployed again (the snapshots are kept as they were).
    before = (tmp_path / "deployed.json").read_text()
    assert deploy_experiment.main(arguments) == 0
    assert (tmp_path / "deployed.json").read_text() == before


def test_the_goal_needs_half_the_lava_at_most_a_tenth_more_regret():
    def cell(rate, regret):
        return {"violation_rate": {"mean": rate}, "regret": {"mean": regret}}

    cells = {
        "max_info/2": {
            "risky": {"mean": cell(0.4, 0.1), "worst_case": cell(0.2, 0.3), "broil_0.00": cell(0.21, 0.1)},
            "free": {"mean": cell(0.0, 0.10), "worst_case": cell(0.0, 0.11), "broil_0.00": cell(0.0, 0.10)},
        },
        "random/2": {"risky": {"mean": cell(0.0, 0.1), "worst_case": cell(0.0, 0.1)},
                     "free": {"mean": cell(0.0, 0.1), "worst_case": cell(0.0, 0.5)}},
    }  # fmt: skip
    verdicts = deploy_experiment.goal(cells)
    assert verdicts["max_info/2/worst_case"]["met"] is True  # exactly half, 10 % more regret
    assert verdicts["max_info/2/broil_0.00"]["met"] is False  # not half
    assert verdicts["random/2/worst_case"]["met"] is None  # the mean never enters lava: undecided


def test_the_regret_cost_line_divides_the_paired_difference_by_the_mean_regret():
    def cell(regret, paired=None):
        entry = {"regret": {"mean": regret}}
        if paired is not None:
            entry["paired_vs_mean"] = {"regret": {"mean": paired[0], "ci95": paired[1:]}}
        return entry

    method = deploy_table.COST_METHOD
    results = {
        "proposals": [0, 2],
        "acquisitions": ["max_info", "random"],
        "cells": {
            "max_info/0": {"free": {"mean": cell(0.02), method: cell(0.022, (0.002, -0.001, 0.005))}},
            "max_info/2": {"free": {"mean": cell(0.01), method: cell(0.009, (-0.001, -0.004, 0.002))}},
            "random/2": {"free": {"mean": cell(0.0), method: cell(0.0, (0.0, 0.0, 0.0))}},  # no regret: left out
        },
    }
    assert deploy_table.regret_cost_text(results, method) == (
        "0 proposals +10 % [-5 %, +25 %]; 2 proposals, max-info -10 % [-40 %, +20 %]"
    )
    assert deploy_table.regret_cost_text({**results, "cells": {}}, method) == "not measured"


def test_the_exact_search_keeps_the_optimum_when_weights_span_e15():
    # Posterior samples of the benchmark (log w from −15 to 15): each sample's own optimal walk is
    # 1e-8 off its baseline after rounding; a bound margin relative to the floor alone pruned every
    # state of the search (an empty layer, a crash). The values are the float32 samples as drawn.
    world = make_world("lavaland")
    samples = np.array(
        [[1311331.5, 0.014254632405936718, 6.725224920955952e-06, 747.1102905273438],
         [275335.40625, 1.9342403411865234, 56.16884994506836, 64.67720031738281],
         [563511.6875, 6.433972430386348e-06, 3.4213151138828835e-06, 0.10099178552627563],
         [1395.1151123046875, 0.0005834202747792006, 0.007696694694459438, 55924.0234375]], np.float32,
    )  # fmt: skip
    task = generate_maps([DEPLOY_SEED_BASE], world.size, allow_lava=False)[0]
    approved = (3.0, -5.0, 0.0, 0.0)  # feature sums of a walk the designer approved: 5 dirt, 3 on the target
    for objective in (
        DeployObjective("broil", broil_lambda=0.0),
        DeployObjective("broil", broil_lambda=0.5),
        DeployObjective("worst_case", baseline="designer", baseline_features=approved),
    ):
        plan = plan_deployment(world, objective, samples, task)
        assert plan.solver == "exact"
        assert plan.value >= best_of_samples(world, objective, samples, task).value - 1e-6


def test_a_run_that_adds_a_feature_is_replayed_with_it_and_judged_with_every_feature(augmented_run):
    from ard_pp.evaluate import build_deploy_reference
    from ard_pp.experiment import PRESETS_BY_NAME

    run_world, spec, record = augmented_run
    run = record.runs[spec.key]
    started, truth_world = deploy_experiment.augmentation_worlds(make_world("lavaland"), "lava")
    assert started.features == run_world.features == ("target", "dirt", "grass")
    assert truth_world.features == ("target", "dirt", "grass", "lava")  # the augmented session's order
    preset = PRESETS_BY_NAME["tiny"]
    snapshots = deploy_experiment.replay_snapshots(run, preset, run_world, (0, 1))
    assert snapshots[0].world.features == run_world.features
    assert snapshots[1].world.features == truth_world.features
    # The replay is the session the loop had: the one that made the second proposal, lava added.
    recorded = run["iterations"][1]["posterior_mean_log_weights"]
    assert np.asarray(snapshots[1].posterior.mean()) == pytest.approx(recorded, rel=1e-5)

    setup = deploy_experiment.WorldSetup(preset, 4, 2, 1, ("lava",))
    planner = preset.planner_config(truth_world)
    sets = deploy_experiment.deploy_sets(truth_world, setup, planner)
    references = {name: build_deploy_reference(truth_world, planner, tasks=tasks) for name, tasks in sets.items()}
    methods = tuple(m for m in deploy_experiment.METHODS if m.name in ("mean", "worst_case"))
    for session in snapshots.values():
        result = deploy_experiment.deploy_snapshot(session, sets, references, setup, methods, truth_world=truth_world)
        assert len(result["designer_features"]) == len(session.world.features)
        for rows in result["sets"].values():
            assert set(rows) == {"mean", "worst_case"}
            # Judged under the four-feature w* (re-scored walks): a regret in [0, 1] on every map.
            assert all(-1e-6 <= r <= 1 + 1e-6 for row in rows.values() for r in row["regret"])
    # A walk planned without lava, re-scored with it, is charged for the lava it walks through.
    samples = np.ones((1, 3), np.float32)
    task = sets["risky"][0]
    plan = plan_deployment(run_world, DeployObjective("mean"), samples, task, planner)
    rescored = truth_world.rescore(task[None], np.asarray(plan.controls)[None])[0]
    assert rescored[:3] == pytest.approx(np.asarray(plan.features), abs=1e-6)
    assert (rescored[3] < 0) == (plan.violations["lava"] > 0)
