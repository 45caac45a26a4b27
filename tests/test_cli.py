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


def test_initial_on_lavaland(tmp_path):
    assert main(["initial", "--world", "lavaland", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert {row["design"] for row in summary} == {"true reward w*", "proxy ignoring lava"}
    assert (tmp_path / "initial_task_T1.png").stat().st_size > 10_000


def test_worlds_lists_the_built_in_worlds(capsys):
    assert main(["worlds", "--json"]) == 0
    rows = {row["name"]: row for row in json.loads(capsys.readouterr().out)}
    assert rows["highway"]["task_dim"] == 6 and rows["highway"]["num_devel"] == 274_400
    assert rows["lavaland"]["task_dim"] == 102 and rows["lavaland"]["features"] == ["target", "dirt", "grass", "lava"]
    assert rows["lavaland"]["entry_point"] == "ard_pp.env.lavaland:LavalandWorld"
    assert main(["worlds"]) == 0
    assert "lavaland" in capsys.readouterr().out


def test_demo_on_lavaland(tmp_path, capsys):
    out = tmp_path / "demo"
    argv = ["demo", "--world", "lavaland", "--preset", "tiny", "--iterations", "2", "--out", str(out)]
    assert main(argv) == 0
    for name in ("regret.png", "edge_case_ratio.png", "proposals_max_info.png", "proposals_random.png"):
        assert (out / name).stat().st_size > 5_000, name
    runs = json.loads((out / "demo_runs.json").read_text())
    assert runs["world"] == "lavaland" and set(runs["runs"]) == {"joint/max_info/seed0", "joint/random/seed0"}
    printed = capsys.readouterr().out
    assert "assisted design on 'lavaland'" in printed
    # The planner is called by the name `ard worlds` lists for it, in both of the demo's parts.
    assert "(exact planner;" in printed and "planner 'exact')" in printed
    assert main(["worlds", "--json"]) == 0
    assert {row["name"]: row for row in json.loads(capsys.readouterr().out)}["lavaland"]["planners"] == ["exact"]


def test_demo_plans_everything_on_the_executor_its_flags_ask_for(tmp_path, monkeypatch):
    """`--workers 2` builds one LocalExecutor(num_threads=2), passed explicitly to every planning
    call of the demo (initial environments, deploy reference, updates, proposals, evaluation,
    pictures): no other executor plans anything."""
    from ard_pp.executors import LocalExecutor

    used = []
    original = LocalExecutor.map_chunks

    def recording(self, *args, **kwargs):
        used.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(LocalExecutor, "map_chunks", recording)
    argv = ["demo", "--world", "lavaland", "--preset", "tiny", "--iterations", "1", "--acquisitions", "random"]
    assert main([*argv, "--workers", "2", "--out", str(tmp_path)]) == 0
    assert len(used) > 10 and len({id(executor) for executor in used}) == 1
    assert used[0].num_threads == 2


def test_demo_refuses_a_planner_the_world_does_not_have(tmp_path):
    import pytest

    with pytest.raises(ValueError, match="unknown planner preset 'paper' on world 'lavaland'"):
        main(["demo", "--world", "lavaland", "--planner", "paper", "--out", str(tmp_path)])


def test_version_and_help_need_no_scientific_stack():
    import subprocess
    import sys

    from ard_pp import __version__

    code = (
        "import sys\n"
        "from ard_pp.cli import main\n"
        "try:\n"
        "    main(sys.argv[1:])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = [m for m in ('jax', 'numpy', 'grpc', 'matplotlib') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    for argv in (["--help"], ["--version"], ["serve", "--help"], ["world", "serve", "--help"], ["demo", "--help"]):
        result = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, (argv, result.stderr)
    version = subprocess.run([sys.executable, "-m", "ard_pp.cli", "--version"], capture_output=True, text=True)
    assert version.stdout.strip() == f"ard {__version__}"


def test_every_flag_has_help_text():
    from ard_pp.cli import build_parser
    from ard_pp_service.app import settings_from_args

    def flags(parser):
        for action in parser._actions:
            if hasattr(action, "choices") and isinstance(action.choices, dict):
                for sub in action.choices.values():
                    yield from flags(sub)
            elif action.option_strings and action.dest != "help":
                yield parser.prog, action

    import argparse
    from unittest import mock

    parsers = [build_parser()]
    with mock.patch.object(
        argparse.ArgumentParser, "parse_args", lambda self, argv=None: parsers.append(self) or exit(0)
    ):
        try:
            settings_from_args([])
        except SystemExit:
            pass
    missing = [(prog, a.option_strings) for parser in parsers for prog, a in flags(parser) if not a.help]
    assert not missing


def test_bad_flags_fail_before_any_work(tmp_path):
    import subprocess
    import sys

    cases = [
        (["demo", "--acquisitions", "max_info,foo", "--out", str(tmp_path)], "unknown acquisition"),
        (["demo", "--world", "racetrack", "--out", str(tmp_path)], "unknown world"),
        (["demo", "--iterations", "0", "--out", str(tmp_path)], "positive integer"),
        (["demo", "--designer-beta", "0", "--out", str(tmp_path)], "--designer-beta must be a positive"),
        (["serve", "--tls-cert", str(tmp_path / "missing.pem"), "--tls-key", str(tmp_path / "k.pem")], "cannot read"),
        (["world", "serve", "--world", "racetrack"], "unknown world"),
    ]
    for argv, message in cases:
        result = subprocess.run([sys.executable, "-m", "ard_pp.cli", *argv], capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and message in result.stderr, (argv, result.stderr)
        assert "Traceback" not in result.stderr
    assert not any(tmp_path.iterdir())  # nothing was planned or written
