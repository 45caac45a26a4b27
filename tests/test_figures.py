"""The run figures count iterations as the tables do and keep every value in view."""

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg

from ard_pp.figures import edge_case_ratio_figure


def _run(acquisition: str, seed: int, ratios: list[float]) -> dict:
    return {
        "spec": {"mode": "joint", "acquisition": acquisition, "seed": seed},
        "complete": True,
        "iterations": [{"iteration": i, "edge_case_ratio": r} for i, r in enumerate(ratios)],
    }


def test_edge_case_ratios_are_numbered_from_one_and_zeros_stay_on_the_chart():
    runs = {
        "a": _run("max_info", 0, [0.0, 2.0, 1.5]),
        "b": _run("max_info", 1, [0.0, 1.0, 0.5]),
        "c": _run("random", 0, [0.4, 0.0, 0.2]),
    }
    fig = edge_case_ratio_figure(runs, ["joint"])
    ax = fig.axes[0]
    lines = {line.get_label(): line for line in ax.get_lines() if not line.get_label().startswith("_")}
    assert set(lines) == {"max_info", "random"}
    np.testing.assert_array_equal(lines["max_info"].get_xdata(), [1, 2, 3])  # the table's iterations 1..T
    np.testing.assert_allclose(lines["max_info"].get_ydata(), [0.0, 1.5, 1.0])
    assert ax.get_yscale() == "linear"
    low, high = ax.get_ylim()
    assert low == 0.0 and high >= 1.5  # the zero ratios are drawn, not sent to minus infinity
    FigureCanvasAgg(fig).draw()  # tick labels are made at drawing
    ticks = [label.get_text() for label in ax.get_yticklabels()]
    assert ticks and all(tick.replace(".", "").replace("−", "").isdigit() for tick in ticks), ticks


def test_a_mode_without_complete_runs_says_so():
    fig = edge_case_ratio_figure({"a": {**_run("max_info", 0, [1.0]), "complete": False}}, ["joint"])
    assert [text.get_text() for text in fig.axes[0].texts] == ["no complete runs yet"]


def test_the_proposals_of_a_run_that_grew_a_feature_are_refused_with_the_features_named(augmented_run, tmp_path):
    import pytest

    from ard_pp.figures import plot_proposals

    world, spec, record = augmented_run  # lava added after the first proposal
    with pytest.raises(ValueError, match=r"features \['target', 'dirt', 'grass', 'lava'\], not world 'lavaland'"):
        plot_proposals(record.runs[spec.key], world.default_planner, str(tmp_path / "p.png"), world=world)
