"""The `ard initial` command (the demo is tested in test_experiment.py)."""

import json

from ard_pp.cli import main


def test_initial_plans_and_renders_the_initial_tasks(tmp_path, capsys):
    assert main(["initial", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "initial_task_T1.png").stat().st_size > 10_000
    assert (tmp_path / "initial_task_T2.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert len(summary) == 4
    by_design = {(row["task"], row["design"]): row["true_reward"] for row in summary}
    # The true reward does at least as well as the cone-blind proxy under the true reward on T2.
    assert by_design[("T2", "true reward w*")] > by_design[("T2", "proxy ignoring cones")]
    assert "T2" in capsys.readouterr().out
