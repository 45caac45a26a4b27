"""Figures of design runs: regret curves with bands, edge-case ratios, proposed environments.

Drawn on `matplotlib.figure.Figure` objects: matplotlib's global backend is never touched.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ard_pp.env.base import World, true_weight_vector
from ard_pp.executors import Executor
from ard_pp.plan import plan_trajectories
from ard_pp.render import draw_environment, figure_size

COLOURS = {"max_info": "tab:blue", "random": "tab:orange", "difficult": "tab:green", "violations": "tab:red"}


def regret_series(runs: dict[str, dict[str, Any]], mode: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """acquisition -> (posterior regret (seeds, T + 1), proxy regret (seeds, T + 1)) of complete runs."""
    grouped = defaultdict(list)
    for run in runs.values():
        if run["spec"]["mode"] != mode or not run.get("complete") or "final" not in run:
            continue
        posterior = [row["regret_posterior"] for row in run["iterations"]] + [run["final"]["regret_posterior"]]
        proxy = [row["regret_proxy"] for row in run["iterations"]] + [run["final"]["regret_proxy"]]
        grouped[run["spec"]["acquisition"]].append((posterior, proxy))
    return {a: (np.array([p for p, _ in rows]), np.array([q for _, q in rows])) for a, rows in grouped.items()}


def _say_no_runs_yet(ax: Any) -> None:
    ax.text(0.5, 0.5, "no complete runs yet", ha="center", va="center", transform=ax.transAxes, color="0.4")


def plot_regret(runs: dict[str, dict[str, Any]], modes: list[str], path: str, title: str = "") -> None:
    """Mean regret and its 5–95 % band over seeds per acquisition; proxies dashed."""
    fig = Figure(figsize=(5.5 * len(modes), 4))
    axes = fig.subplots(1, len(modes), squeeze=False)
    for ax, mode in zip(axes[0], modes):
        series = regret_series(runs, mode)
        if not series:
            _say_no_runs_yet(ax)
        for acquisition, (posterior, proxy) in sorted(series.items()):
            colour = COLOURS.get(acquisition, None)
            steps = np.arange(posterior.shape[1])
            ax.plot(steps, posterior.mean(axis=0), "-o", ms=3, color=colour, label=f"{acquisition} (posterior)")
            if len(posterior) > 1:
                low, high = np.percentile(posterior, [5, 95], axis=0)
                ax.fill_between(steps, low, high, color=colour, alpha=0.15)
            ax.plot(steps, proxy.mean(axis=0), "--", color=colour, alpha=0.8, label=f"{acquisition} (proxy)")
        ax.set_title(f"{mode} mode")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("proposals answered (iteration i's proposal is answered at i; 0: initial only)")
        ax.set_ylabel("relative regret on the deploy sample")
        ax.grid(alpha=0.3)
        if series:
            ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def plot_edge_case_ratio(runs: dict[str, dict[str, Any]], modes: list[str], path: str) -> None:
    """`edge_case_ratio_figure` saved to `path`."""
    edge_case_ratio_figure(runs, modes).savefig(path, dpi=110)


def edge_case_ratio_figure(runs: dict[str, dict[str, Any]], modes: list[str]) -> Figure:
    """Mean edge-case ratio of the proposed environments per iteration and acquisition (complete
    runs), with the 5–95 % band over seeds; one panel per mode.

    Iteration i (1..T) is the i-th proposal, as in the tables and the regret figure (where it is
    answered at i). A linear axis, so that a ratio of 0 (no regret on the proposal) stays in view.
    """
    fig = Figure(figsize=(5.5 * len(modes), 3.6))
    axes = fig.subplots(1, len(modes), squeeze=False)
    for ax, mode in zip(axes[0], modes):
        grouped = defaultdict(list)
        for run in runs.values():
            if run["spec"]["mode"] == mode and run.get("complete") and run["iterations"]:
                grouped[run["spec"]["acquisition"]].append([row["edge_case_ratio"] for row in run["iterations"]])
        if not grouped:
            _say_no_runs_yet(ax)
        for acquisition, rows in sorted(grouped.items()):
            length = min(len(r) for r in rows)
            values = np.array([r[:length] for r in rows], np.float64)
            iterations = np.arange(1, length + 1)
            colour = COLOURS.get(acquisition)
            ax.plot(iterations, np.nanmean(values, axis=0), "-o", ms=3, color=colour, label=acquisition)
            if len(values) > 1:
                ax.fill_between(iterations, *np.nanpercentile(values, [5, 95], axis=0), color=colour, alpha=0.12)
        ax.axhline(1.0, color="k", lw=0.8, ls=":")
        ax.set_ylim(bottom=0)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_title(f"{mode} mode")
        ax.set_xlabel("iteration (proposal number)")
        ax.set_ylabel("edge-case ratio (regret there / on deploy)")
        ax.grid(alpha=0.3)
        if grouped:
            ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_proposals(
    run: dict[str, Any],
    planner: Any,
    path: str,
    max_rows: int = 6,
    world: World | None = None,
    executor: Executor | None = None,
) -> None:
    """The proposed environments of a run with the plans of the posterior mean, the designer's
    proxy (where recorded) and w*, on `world` (the default world when None), planned on `executor`
    (a fresh `LocalExecutor()` when None).

    Environments of worlds that draw wide (the highway) stack in one column; square ones (Lavaland)
    sit side by side, three to a row.
    """
    from ard_pp.env import default_world

    world = world if world is not None else default_world()
    rows = run["iterations"][:max_rows]
    if not rows:
        return
    grown = [row["features"] for row in rows if row.get("features", list(world.features)) != list(world.features)]
    if grown:  # a run that adds a feature (RunSpec.add_feature) plans its rows in more than one world
        raise ValueError(
            f"the run's rows have features {grown[0]}, not world {world.name!r}'s {list(world.features)}: "
            "plot the rows of one feature set with the world that has it"
        )
    tasks = np.array([row["proposed_task"] for row in rows], np.float32)
    plans_of = {"posterior mean": np.exp(np.array([row["posterior_mean_log_weights"] for row in rows], np.float32))}
    if all("proxy" in row for row in rows):
        plans_of["proxy"] = np.array([row["proxy"] for row in rows], np.float32)
    plans_of["true reward w*"] = np.tile(true_weight_vector(world), (len(rows), 1))
    plans = plan_trajectories(
        np.concatenate(list(plans_of.values())),
        np.concatenate([tasks] * len(plans_of)),
        planner,
        world,
        executor=executor,
    )
    width, height = figure_size(world)
    columns = 1 if width > 1.8 * height else min(3, len(rows))
    grid_rows = -(-len(rows) // columns)
    fig = Figure(figsize=(width * columns, height * 0.85 * grid_rows + 0.3))
    axes = fig.subplots(grid_rows, columns, squeeze=False)
    for ax in axes.flat[len(rows) :]:
        ax.set_axis_off()
    for i, row in enumerate(rows):
        trajectories = {label: plans.states[k * len(rows) + i] for k, label in enumerate(plans_of)}
        title = (
            f"iteration {row['iteration'] + 1}: {run['spec']['acquisition']}, score "
            f"{row['proposal_score']:.3f} ± {row['proposal_standard_error']:.3f}, "
            f"edge-case ratio {row['edge_case_ratio']:.2f}"
        )
        draw_environment(tasks[i], trajectories, ax=axes.flat[i], title=title, world=world)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
