"""Design runs recorded to JSON: an interrupted run resumes to exactly what an uninterrupted one gives;
the demo command end to end at tiny sizes."""

import json

import pytest

from ard_pp.cli import main
from ard_pp.experiment import PRESETS_BY_NAME, ExperimentRecord, RunSpec, run_experiment

TINY = PRESETS_BY_NAME["tiny"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("experiment") / "runs.json")
    record = run_experiment([RunSpec(0, "max_info", "joint")], TINY, path, log=lambda m: None)
    return path, record


def test_runs_are_recorded_per_iteration(finished):
    _, record = finished
    run = record.runs["joint/max_info/seed0"]
    assert run["complete"] and len(run["iterations"]) == TINY.num_iterations
    row = run["iterations"][0]
    assert {"regret_posterior", "regret_proxy", "proposal_score", "edge_case_ratio", "proposed_task"} <= set(row)
    assert 0 <= row["regret_posterior"] and row["edge_case_ratio"] > 0
    assert row["seconds"] > 0 and run["machine"]["cpu_count"] >= 1 and run["machine"]["device"]


def test_an_interrupted_run_resumes_to_the_same_result(finished, tmp_path):
    path, record = finished
    full = record.runs["joint/max_info/seed0"]
    # Cut the file back to its state after the first iteration, as if the process had been killed.
    partial = json.loads(json.dumps(full))
    partial["iterations"] = partial["iterations"][:1]
    partial["complete"] = False
    partial.pop("final")
    cut = tmp_path / "runs.json"
    cut.write_text(json.dumps({"preset": record.preset, "runs": {"joint/max_info/seed0": partial}}))
    messages = []
    resumed = run_experiment([RunSpec(0, "max_info", "joint")], TINY, str(cut), log=messages.append)
    assert any("resuming" in m for m in messages)
    again = resumed.runs["joint/max_info/seed0"]
    assert again["complete"]
    for a, b in zip(again["iterations"], full["iterations"]):
        assert a["proposed_task"] == b["proposed_task"]
        assert a["regret_posterior"] == pytest.approx(b["regret_posterior"], rel=1e-4)
    assert ExperimentRecord.load(str(cut)).runs["joint/max_info/seed0"]["complete"]


def test_the_experiment_script_reports_on_a_recorded_file_without_running(finished, tmp_path, capsys):
    import shutil

    from benchmarks import paper_experiment

    path, _ = finished
    arguments = ["--preset", "tiny", "--modes", "joint", "--out", str(tmp_path), "--report"]
    with pytest.raises(SystemExit, match="no .*runs.json to report on"):
        paper_experiment.main(arguments)
    shutil.copy(path, tmp_path / "runs.json")
    before = (tmp_path / "runs.json").read_text()
    assert paper_experiment.main(arguments) == 0
    assert (tmp_path / "runs.json").read_text() == before  # nothing ran
    for name in ("regret.png", "edge_case_ratio.png"):
        assert (tmp_path / name).stat().st_size > 1000, name
    assert "| joint | max_info | " in (tmp_path / "results.md").read_text()
    timing = json.loads((tmp_path / "timing.json").read_text())
    assert timing["seconds"]["complete_runs"]["count"] == 1 and timing["seconds"]["complete_runs"]["mean"] > 0
    assert timing["seconds_this_invocation"] is None
    assert timing["runs_recorded_on"][0]["cpu_count"] >= 1 and timing["written_on"]["versions"]["jax"]
    with pytest.raises(SystemExit, match="holds world 'highway', preset 'tiny'"):
        paper_experiment.main(["--preset", "reduced", "--out", str(tmp_path), "--report"])


def test_a_file_from_other_sizes_is_refused(finished):
    import dataclasses

    path, _ = finished
    with pytest.raises(ValueError, match="use a new file"):
        run_experiment([RunSpec(0, "max_info", "joint")], dataclasses.replace(TINY, num_iterations=3), path)


def test_demo_command_runs_end_to_end(tmp_path, capsys):
    assert main(["demo", "--preset", "tiny", "--out", str(tmp_path), "--iterations", "1"]) == 0
    for name in (
        "initial_task_T1.png",
        "regret.png",
        "edge_case_ratio.png",
        "proposals_max_info.png",
        "demo_runs.json",
    ):
        assert (tmp_path / name).stat().st_size > 1000, name
    out = capsys.readouterr().out
    assert "joint/max_info/seed0" in out and "joint/random/seed0" in out


def test_demo_refuses_a_saved_run_of_other_sizes_with_a_clear_message(tmp_path, capsys):
    assert main(["demo", "--preset", "tiny", "--out", str(tmp_path), "--iterations", "1"]) == 0
    assert main(["demo", "--preset", "tiny", "--out", str(tmp_path), "--iterations", "2"]) == 2
    assert "--fresh" in capsys.readouterr().err


def test_a_run_spec_names_its_augmentation_and_refuses_a_moment_without_a_feature():
    assert RunSpec(3, "random", "joint").key == "joint/random/seed3"
    assert RunSpec(3, "random", "joint", "lava", 2).key == "joint/random/seed3/+lava@2"
    with pytest.raises(ValueError, match="add_after is set but add_feature is not"):
        RunSpec(0, "random", "joint", add_after=1)
    with pytest.raises(ValueError, match="add_after must be >= 0"):
        RunSpec(0, "random", "joint", "lava", -1)


def test_a_run_adds_its_feature_after_the_named_proposal_and_resumes_to_the_same_run(augmented_run, tmp_path):
    world, spec, record = augmented_run
    run = record.runs[spec.key]
    assert run["spec"]["add_feature"] == "lava" and run["spec"]["add_after"] == 1
    assert [row["features"] for row in run["iterations"]] == [list(world.features), [*world.features, "lava"]]
    assert [len(row["posterior_mean_log_weights"]) for row in run["iterations"]] == [3, 4]
    assert len(run["final"]["posterior_mean_log_weights"]) == 4
    # Cut before the final evaluation: the replay of both recorded proposals must add the feature
    # between them (after the first), or the final posterior has 3 weights, not 4.
    partial = json.loads(json.dumps(run))
    partial["complete"] = False
    partial.pop("final")
    cut = tmp_path / "runs.json"
    cut.write_text(json.dumps({"preset": record.preset, "world": "lavaland", "runs": {spec.key: partial}}))
    again = run_experiment([spec], TINY, str(cut), log=lambda m: None, world=world).runs[spec.key]
    assert again["complete"] and again["iterations"] == run["iterations"]
    assert again["final"]["posterior_mean_log_weights"] == pytest.approx(run["final"]["posterior_mean_log_weights"])


def test_a_run_refuses_a_feature_its_world_cannot_add():
    from ard_pp.env import make_world

    with pytest.raises(ValueError, match="cannot add 'speed'"):
        run_experiment([RunSpec(0, "random", "joint", "speed", 1)], TINY, "/nonexistent/runs.json",
                       log=lambda m: None, world=make_world("lavaland"))  # fmt: skip
