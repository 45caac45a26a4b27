"""Deploying the posterior (issue 25, "Measured benefit"): IRD's experiment through the design loop.

For each seed and acquisition (max-info, random) the design loop runs with the simulated designer
(proxies on the world's initial environments, on Lavaland the two lava-free maps; then proposals
answered by the designer), recorded in runs.json by `ard_pp.experiment` (resumable). The session is
replayed from that file and its posterior snapshotted after 0, 2 and 5 proposals; S posterior
samples (`posterior_weight_samples`) are deployed with `ard_pp.deploy.plan_deployment` on fixed
deploy environments under every method of `METHODS`: the designer's last proxy (planned as a one-row
sample), the mean, the MAP sample, the worst case (trajectory- and step-wise), BROIL at a λ sweep
(λ = 1 is the mean objective), and two investigation rows (the worst case over unit-normalised
samples, against the optimum and against raw returns), and with the designer baseline (b_s = W_s·φ̄₀,
φ̄₀ the mean feature sums of the proxies' plans on the designer's environments up to the snapshot)
the worst case, the step-wise worst case and BROIL at λ 0 and 0.5; and with the designer scale
(each sample divided by |W_s|·|φ̄₀|, `DeployObjective.scale`) the mean, the worst case against each
sample's optimum and against the designer baseline, the step-wise worst case and BROIL at λ 0 and
0.5 against the designer baseline. Resuming deploys only the methods
a stored snapshot lacks (`--methods` names a subset). Measured per method: the share of deploy
paths that violate (Lavaland: enter lava), and the relative regret under the true reward w*
(`ard_pp.evaluate`: (R*(ξ*) − R*(ξ)) / (R*(ξ*) − R_min)), on the risky environments and, on
Lavaland, on lava-free deploy maps (the regret cost of risk aversion where there is no lava).

Lavaland's deploy maps: the first `--risky` maps of the held-out deploy set on which w*'s walk
avoids lava and the walk of w* with the lava weight set to 0 enters it (lava lies on the way and can
be avoided at a cost); lava-free maps: the deploy set's seeds generated without lava. The highway:
the first tasks of the fixed deploy sample, violations (collisions, off-road, ...) instead of lava.

    python -m benchmarks.deploy_experiment --world lavaland --seeds 10 --out benchmarks/results/deploy_lavaland
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from ard_pp import design
from ard_pp.deploy import (
    MAX_SAMPLES,
    DeployObjective,
    DeployPlan,
    cvar,
    designer_features,
    log_posterior_of,
    plan_deployment,
    sample_returns,
)
from ard_pp.env import make_world
from ard_pp.env.base import World
from ard_pp.errors import InvalidInputError
from ard_pp.evaluate import DeployReference, build_deploy_reference, deploy_sample, true_weights_for
from ard_pp.experiment import PRESETS_BY_NAME, ExperimentPreset, RunSpec, design_config, run_experiment

log = logging.getLogger("deploy_experiment")

ACQUISITIONS = ("max_info", "random")
PROPOSALS = (0, 2, 5)
MODE = "independent"
LAMBDAS = (0.0, 0.25, 0.5, 0.75, 1.0)
CVAR_ALPHA = 0.1  # BROIL's tail: the worst 10 % of the samples
DESIGNER_LAMBDAS = (0.0, 0.5)
RISK_AVERSE = (
    "worst_case", "worst_case_stepwise", "broil_0.00", "broil_0.25", "broil_0.50", "broil_0.75",
    "worst_case_designer", "worst_case_stepwise_designer", *(f"broil_{lam:.2f}_designer" for lam in DESIGNER_LAMBDAS),
    "worst_case_scaled", "worst_case_scaled_designer", "worst_case_stepwise_scaled_designer",
    *(f"broil_{lam:.2f}_scaled_designer" for lam in DESIGNER_LAMBDAS),
)  # fmt: skip


@dataclass(frozen=True)
class Method:
    """A deployment: which weights (`samples`: the posterior's, `unit`: each sample divided by its sum,
    `proxy`: the designer's last proxy) under which objective (`map` gets the log posterior)."""

    name: str
    objective: DeployObjective
    samples: str = "posterior"


def broil_name(lam: float) -> str:
    return f"broil_{lam:.2f}"


METHODS = (
    Method("proxy", DeployObjective("mean"), "proxy"),
    Method("mean", DeployObjective("mean")),
    Method("map", DeployObjective("map")),
    Method("worst_case", DeployObjective("worst_case")),
    Method("worst_case_stepwise", DeployObjective("worst_case_stepwise")),
    *(Method(broil_name(lam), DeployObjective("broil", broil_lambda=lam, cvar_alpha=CVAR_ALPHA)) for lam in LAMBDAS),
    # Investigation: the samples' scales span e^±15, so the optimum-relative worst case follows the
    # largest-scale samples; these remove the scale (and, for `raw`, the baseline: IRD's max-min of returns).
    Method("worst_case_unit", DeployObjective("worst_case"), "unit"),
    Method("worst_case_raw_unit", DeployObjective("worst_case", baseline="none"), "unit"),
    # The designer baseline, b_s = W_s·φ̄₀ with φ̄₀ the mean feature sums of the proxies' plans on the
    # designer's environments (`designer_features` of the snapshot's evidence): samples compared relative
    # to the behaviour the designer approved, as IRD's risk-averse planner does, not to their own optimum.
    Method("worst_case_designer", DeployObjective("worst_case", baseline="designer")),
    Method("worst_case_stepwise_designer", DeployObjective("worst_case_stepwise", baseline="designer")),
    *(
        Method(
            f"{broil_name(lam)}_designer",
            DeployObjective("broil", baseline="designer", broil_lambda=lam, cvar_alpha=CVAR_ALPHA),
        )
        for lam in DESIGNER_LAMBDAS
    ),
    # The designer scale (`DeployObjective.scale`): each sample in units of its own return of the
    # approved behaviour, W_s / |W_s|·|φ̄₀|, so the posterior's scale (which proxies barely pin down,
    # e^±15 under the prior) no longer decides which sample is the worst, and a feature the designer
    # never exercised (φ̄₀ = 0: lava on lava-free maps) does not enter the unit.
    Method("mean_scaled", DeployObjective("mean", scale="designer")),
    Method("worst_case_scaled", DeployObjective("worst_case", scale="designer")),
    Method("worst_case_scaled_designer", DeployObjective("worst_case", baseline="designer", scale="designer")),
    Method(
        "worst_case_stepwise_scaled_designer",
        DeployObjective("worst_case_stepwise", baseline="designer", scale="designer"),
    ),
    *(
        Method(
            f"{broil_name(lam)}_scaled_designer",
            DeployObjective("broil", baseline="designer", broil_lambda=lam, cvar_alpha=CVAR_ALPHA, scale="designer"),
        )
        for lam in DESIGNER_LAMBDAS
    ),
)
SAME_AS = {broil_name(1.0): "mean"}  # λ = 1 is the mean objective exactly: the same plan, not planned twice


@dataclass(frozen=True)
class WorldSetup:
    """Sizes per world: the design loop's preset, S, and how many deploy environments."""

    preset: ExperimentPreset
    num_samples: int
    num_risky: int
    num_free: int
    violations: tuple[str, ...] | None  # the violations that count as "entering" (None: all of the world's)


SETUPS = {
    # Exact planning is cheap: the IRD benchmark's sizes (benchmarks/lavaland_ird.py), 5 proposals.
    "lavaland": WorldSetup(
        dataclasses.replace(PRESETS_BY_NAME["ird"], num_iterations=max(PROPOSALS)), 64, 80, 40, ("lava",)
    ),
    # The MPC is not: the reduced preset on the quick planner, few deploy tasks, fewer samples.
    "highway": WorldSetup(
        dataclasses.replace(
            PRESETS_BY_NAME["reduced"],
            name="deploy-highway",
            num_iterations=max(PROPOSALS),
            num_deploy_tasks=50,
            planner="quick",
        ),
        16,
        8,
        0,
        None,
    ),  # fmt: skip
}


def interval(values: Any) -> list[float]:
    """The 95 % t interval of a mean over seeds ([nan, nan] below two values)."""
    array = np.asarray(values, dtype=np.float64)
    if len(array) < 2:
        return [float("nan"), float("nan")]
    half = float(stats.t.ppf(0.975, len(array) - 1) * np.std(array, ddof=1) / np.sqrt(len(array)))
    return [float(array.mean() - half), float(array.mean() + half)]


def lava_free_maps(world: World, count: int) -> NDArray[np.float32]:
    """Lavaland: the deploy set's first `count` seeds generated without lava (held out, like the deploy set)."""
    from ard_pp.env.lavaland import DEPLOY_SEED_BASE, generate_maps

    return generate_maps(DEPLOY_SEED_BASE + np.arange(count), world.size, allow_lava=False)  # type: ignore[attr-defined]


def risky_lavaland_maps(world: World, count: int, planner: Any) -> NDArray[np.float32]:
    """The first `count` deploy maps where w*'s walk avoids lava and w* without its lava weight enters it."""
    from ard_pp.plan import plan_trajectories

    deploy = world.deploy_tasks()
    truth = true_weights_for(world)
    blind = truth.copy()
    blind[list(world.features).index("lava")] = 0.0
    chosen: list[int] = []
    size = min(1000, max(64, 8 * count))  # about a fifth of the deploy maps qualify
    for low in range(0, len(deploy), size):
        block = deploy[low : low + size]
        careful = plan_trajectories(np.tile(truth, (len(block), 1)), block, planner, world).violations["lava"]
        careless = plan_trajectories(np.tile(blind, (len(block), 1)), block, planner, world).violations["lava"]
        chosen += [low + int(i) for i in np.flatnonzero((careful == 0) & (careless > 0))]
        if len(chosen) >= count:
            break
    if len(chosen) < count:
        raise ValueError(f"only {len(chosen)} deploy maps have lava worth avoiding, asked for {count}")
    return deploy[chosen[:count]]


def augmentation_worlds(world: World, name: str) -> tuple[World, World]:
    """(the world the design loop starts in, the world with `name`) for a run that adds `name` late:
    `world` without it when it is one of its active features, else `world` and `world` with it."""
    if name in world.features:
        rest = tuple(f for f in world.features if f != name)
        return make_world(world.name, features=rest), make_world(world.name, features=(*rest, name))
    if name not in world.extra_features:
        raise SystemExit(f"--add-feature: world {world.name!r} has no feature {name!r}")
    return world, world.with_feature(name)


def deploy_sets(world: World, setup: WorldSetup, planner: Any) -> dict[str, NDArray[np.float32]]:
    """name -> deploy environments: `risky` (lava on the way / the highway's deploy sample) and `free`."""
    if world.name != "lavaland":
        return {"risky": deploy_sample(world, setup.num_risky)}
    sets = {"risky": risky_lavaland_maps(world, setup.num_risky, planner)}
    if setup.num_free:
        sets["free"] = lava_free_maps(world, setup.num_free)
    return sets


def replay_snapshots(
    run: dict[str, Any], preset: ExperimentPreset, world: World, proposals: tuple[int, ...]
) -> dict[int, design.DesignSession]:
    """The run's session after each number of proposals in `proposals`, replayed from its record (the
    simulated designer is seeded, so the replay is the session the loop had). A run that adds a
    feature (`RunSpec.add_feature`) adds it at the same point, so its snapshot after `add_after`
    proposals is the session that made the next proposal: with the feature."""
    spec = RunSpec(**run["spec"])
    config = design_config(preset, spec.mode, world)
    session = design.start_session(config, seed=spec.seed)
    for task in world.initial_tasks():
        session = design.simulated_update(session, task[None])
    snapshots = {}
    for answered in range(max(proposals) + 1):
        session = spec.augmented(session, answered)
        if answered in proposals:
            snapshots[answered] = session
        if answered < max(proposals):
            proposed = np.asarray(run["iterations"][answered]["proposed_task"], np.float32)[None]
            session = design.simulated_update(session, proposed)
    return snapshots


def relative_regret(
    features: NDArray[np.float32], truth: NDArray[np.float32], reference: DeployReference, number: int
) -> float:
    """(R*(ξ*) − R*(ξ)) / (R*(ξ*) − R_min) of a plan with feature sums `features` (F,) on deploy
    environment `number` of `reference`."""
    true_return = float(np.sum(truth * np.asarray(features, np.float32)))
    span = reference.true_rewards[number] - reference.reward_min
    return float((reference.true_rewards[number] - true_return) / span)


def deploy_snapshot(
    session: design.DesignSession,
    sets: dict[str, NDArray[np.float32]],
    references: dict[str, DeployReference],
    setup: WorldSetup,
    methods: tuple[Method, ...],
    stored: dict[str, Any] | None = None,
    truth_world: World | None = None,
) -> dict[str, Any]:
    """Every method's plan on every deploy environment.

    Plans are made in the session's world; violations and regret are judged in `truth_world` (the
    session's world when None), whose w* the references were planned with: a session that lacks one
    of its features (a run that adds it later) has its plans re-scored there (`World.rescore`).

    The posterior's own optima b (the frontier's axes) come from the `mean` method's plan where it is
    among `methods`, else from a mean plan planned for them alone (then, where `stored` holds the
    mean's earlier rows, its regrets must be the same: the replayed session is the one deployed before).

    Returns:
      {"sd_log_weights": (F,), "designer_features": φ̄₀ (F,), "sets": {set: {method: {"violated": (M,)
      0/1, "regret": (M,), "mean_r": (M,), "cvar_r": (M,)}}}}: whether the plan violated, its relative
      regret under w*, and the posterior's view of it, E_s r_s and CVaR_α(r), r = W·Φ − b under the S
      posterior samples and their own optima b (the same for every method: the frontier's axes);
      where more than one violation counts, also "violated_by": {violation: (M,) 0/1}.
    """
    world, planner = session.world, session.config.planner
    truth_world = truth_world if truth_world is not None else world
    samples = design.posterior_weight_samples(session, setup.num_samples)
    log_post = log_posterior_of(samples, session.evidence.data(), session.config.model)
    truth = true_weights_for(truth_world)

    def true_features(plan: DeployPlan, task: NDArray[np.float32]) -> NDArray[np.float32]:
        if truth_world.features == world.features:
            return np.asarray(plan.features, np.float32)
        return np.asarray(truth_world.rescore(task[None], np.asarray(plan.controls)[None])[0], np.float32)

    counted = setup.violations or world.violation_names
    posterior = session.posterior
    reference_features = designer_features(session.evidence.observations)
    weights = {
        "posterior": samples,
        "unit": samples / samples.sum(axis=1, keepdims=True),
        "proxy": np.asarray(session.history[-1].proxy, np.float32)[None],
    }
    result: dict[str, Any] = {
        "sd_log_weights": None if posterior is None else posterior.sd().tolist(),
        "designer_features": reference_features.tolist(),
        "sets": {},
    }
    if {"lava", "dirt"} <= set(world.features):  # the samples for which a lava step costs less than a dirt step
        lava, dirt = list(world.features).index("lava"), list(world.features).index("dirt")
        result["share_lava_cheaper_than_dirt"] = float(np.mean(samples[:, lava] < samples[:, dirt]))
    for set_name, tasks in sets.items():
        reference = references[set_name]
        rows: dict[str, dict[str, list[float]]] = {}
        stored_mean = (stored or {}).get("sets", {}).get(set_name, {}).get("mean")
        for number, task in enumerate(tasks):
            baselines: NDArray[np.float64] | None = None
            if not any(m.name == "mean" for m in methods):  # b_s from a mean plan of their own
                own = plan_deployment(world, DeployObjective("mean"), samples, task, planner)
                baselines = own.baselines
                if (
                    stored_mean is not None
                    and relative_regret(true_features(own, task), truth, reference, number)
                    != stored_mean["regret"][number]
                ):
                    raise RuntimeError(f"{set_name} map {number}: the replayed mean plan differs from the stored one")
            for method in sorted(methods, key=lambda m: m.name != "mean"):  # the mean first: its b_s
                if method.name in SAME_AS:
                    continue
                try:
                    plan = plan_deployment(
                        world, method.objective, weights[method.samples], task, planner,
                        log_posterior=log_post if method.objective.kind == "map" else None,
                        baseline_features=reference_features if method.objective.uses_designer_features else None,
                    )  # fmt: skip
                except InvalidInputError as error:  # a step-wise objective on a world without plan_objective
                    log.debug("%s skipped on %s: %s", method.name, world.name, error)
                    continue
                if method.name == "mean":  # b_s, each posterior sample's own optimum on this task
                    baselines = plan.baselines
                features = np.asarray(plan.features, np.float32)
                r = sample_returns(features[None], samples)[0] - (baselines if baselines is not None else 0.0)
                row = rows.setdefault(method.name, {"violated": [], "regret": [], "mean_r": [], "cvar_r": []})
                row["violated"].append(float(sum(plan.violations.get(name, 0) for name in counted) > 0))
                if len(counted) > 1:  # which of them: each violation's own 0/1 per environment
                    by_name = row.setdefault("violated_by", {name: [] for name in counted})
                    for name in counted:
                        by_name[name].append(float(plan.violations.get(name, 0) > 0))
                row["regret"].append(relative_regret(true_features(plan, task), truth, reference, number))
                row["mean_r"].append(float(np.mean(r)))
                row["cvar_r"].append(float(cvar(r[None], CVAR_ALPHA)[0]))
        for alias, source in SAME_AS.items():
            if source in rows and any(m.name == alias for m in methods):
                rows[alias] = rows[source]
        result["sets"][set_name] = rows
    return result


def run_key(seed: int, acquisition: str, proposals: int) -> str:
    """Snapshot key; after 0 proposals every acquisition has the same session, deployed once."""
    return f"seed{seed}/initial" if proposals == 0 else f"seed{seed}/{acquisition}/{proposals}"


def save_json(path: str, data: Any) -> None:
    temporary = path + ".tmp"
    with open(temporary, "w") as handle:
        json.dump(data, handle)
    os.replace(temporary, path)  # atomic: an interruption never leaves half a file


def paired(values: dict[int, float], other: dict[int, float]) -> dict[str, Any]:
    seeds = sorted(set(values) & set(other))
    difference = np.array([values[s] - other[s] for s in seeds])
    return {"mean": float(difference.mean()) if seeds else float("nan"), "ci95": interval(difference)}


def summarise(deployed: dict[str, Any], seeds: list[int], acquisitions: list[str], proposals: tuple[int, ...],
              methods: tuple[Method, ...]) -> dict[str, Any]:  # fmt: skip
    """Per (acquisition, proposals, set, method): means over seeds of the per-seed rates with 95 % t
    intervals; for the risk-averse methods the paired comparison with the mean and the goal's test."""
    cells: dict[str, Any] = {}
    for acquisition in acquisitions:
        for count in proposals:
            keys = {s: run_key(s, acquisition, count) for s in seeds if run_key(s, acquisition, count) in deployed}
            if not keys:
                continue
            cell: dict[str, Any] = {"seeds": len(keys)}
            for set_name in deployed[next(iter(keys.values()))]["sets"]:
                per_seed: dict[str, dict[str, dict[int, float]]] = {}
                for method in methods:
                    stats_of: dict[str, dict[int, float]] = {
                        "violation_rate": {},
                        "regret": {},
                        "mean_r": {},
                        "cvar_r": {},
                    }
                    for seed, key in keys.items():
                        row = deployed[key]["sets"][set_name].get(method.name)
                        if row is None:
                            continue
                        stats_of["violation_rate"][seed] = float(np.mean(row["violated"]))
                        for name, flags in row.get("violated_by", {}).items():
                            stats_of.setdefault(f"violation_rate_{name}", {})[seed] = float(np.mean(flags))
                        for name in ("regret", "mean_r", "cvar_r"):
                            stats_of[name][seed] = float(np.mean(row[name]))
                    # A violation's own share only where every seed recorded it (snapshots deployed
                    # before `violated_by` existed have only the "any violation" flag).
                    stats_of = {
                        k: v for k, v in stats_of.items()
                        if not k.startswith("violation_rate_") or len(v) == len(stats_of["regret"])
                    }  # fmt: skip
                    if stats_of["regret"]:
                        per_seed[method.name] = stats_of
                block: dict[str, Any] = {}
                for name, values in per_seed.items():
                    entry = {
                        stat: {"mean": float(np.mean(list(v.values()))), "ci95": interval(list(v.values()))}
                        for stat, v in values.items()
                    }
                    if name != "mean" and "mean" in per_seed:
                        entry["paired_vs_mean"] = {
                            stat: paired(values[stat], per_seed["mean"][stat]) for stat in ("violation_rate", "regret")
                        }
                    block[name] = entry
                cell[set_name] = block
            cells[f"{acquisition}/{count}"] = cell
    return cells


def goal(cells: dict[str, Any]) -> dict[str, Any]:
    """The issue's goal per (acquisition, proposals) and risk-averse method: its violation (lava-entry)
    rate on the risky maps at most half the mean's, and its regret on the lava-free maps at most 10 %
    above the mean's (both as means over seeds; `absolute_regret_cost` is the difference)."""
    verdicts: dict[str, Any] = {}
    for key, cell in cells.items():
        risky = cell.get("risky", {})
        regret_set = "free" if "free" in cell else "risky"  # without lava-free maps: the cost on the same maps
        free = cell.get(regret_set, {})
        if "mean" not in risky or "mean" not in free:
            continue
        base_rate = risky["mean"]["violation_rate"]["mean"]
        base_regret = free["mean"]["regret"]["mean"]
        for name in RISK_AVERSE + ("worst_case_unit", "worst_case_raw_unit"):  # both baselines' methods
            if name not in risky or name not in free:
                continue
            rate, regret = risky[name]["violation_rate"]["mean"], free[name]["regret"]["mean"]
            # Where the mean never enters lava there is nothing to halve: the goal is undecided (None).
            halves = rate <= 0.5 * base_rate if base_rate > 0 else None
            cost = regret / base_regret - 1.0 if base_regret > 0 else (0.0 if regret == 0 else float("inf"))
            verdicts[f"{key}/{name}"] = {
                "violation_rate": rate, "mean_violation_rate": base_rate,
                "rate_ratio": rate / base_rate if base_rate > 0 else float("nan"),
                "free_regret": regret, "mean_free_regret": base_regret,
                "relative_regret_cost": cost, "absolute_regret_cost": regret - base_regret,
                "regret_set": regret_set, "halves_violations": halves, "regret_cost_within_10pct": bool(cost <= 0.10),
                "met": None if halves is None else bool(halves and cost <= 0.10),
            }  # fmt: skip
    return verdicts


def table(summary: dict[str, Any]) -> str:
    """results.md (and the README block): lava entry / violations and regret per method."""
    cells, setup = summary["cells"], summary["setup"]
    risky_label = "lava maps" if summary["world"] == "lavaland" else "deploy tasks"
    entry = "lava entry" if summary["world"] == "lavaland" else "violating"
    has_free = any("free" in cell for cell in cells.values())
    lines = [
        f"{summary['world'].capitalize()}, {summary['seeds']} seeds, S = {setup['num_samples']} posterior samples, "
        f"{setup['num_risky']} {risky_label}"
        + (f" and {setup['num_free']} lava-free maps" if has_free else "")
        + f", BROIL α = {CVAR_ALPHA}; {summary['machine']}, {summary['date']}. Share of deploy paths {entry} and "
        "relative regret under w* (means over seeds, 95 % t intervals)."
        + (
            f" The design loop starts without `{summary['add_feature']}` and adds it after {summary['add_after']} "
            "proposals; plans are judged with it."
            if summary.get("add_feature")
            else ""
        ),
        "",
        f"| proposals | acquisition | method | {entry} ({risky_label}) | regret ({risky_label}) |"
        + (" regret (lava-free) |" if has_free else ""),
        "|---|---|---|---|---|" + ("---|" if has_free else ""),
    ]
    shown = ("proxy", "mean", "map", "worst_case", "worst_case_stepwise", *(broil_name(x) for x in LAMBDAS[:-1]),
             "worst_case_unit", "worst_case_raw_unit", "worst_case_designer", "worst_case_stepwise_designer",
             *(f"{broil_name(x)}_designer" for x in DESIGNER_LAMBDAS), "mean_scaled", "worst_case_scaled",
             "worst_case_scaled_designer", "worst_case_stepwise_scaled_designer",
             *(f"{broil_name(x)}_scaled_designer" for x in DESIGNER_LAMBDAS))  # fmt: skip

    def value(stat: dict[str, Any]) -> str:
        low, high = stat["ci95"]
        return f"{stat['mean']:.3f} [{low:.3f}, {high:.3f}]" if np.isfinite(low) else f"{stat['mean']:.3f}"

    for key, cell in cells.items():
        acquisition, count = key.split("/")
        if count == "0" and acquisition != summary["acquisitions"][0]:
            continue  # after 0 proposals every acquisition has the same posterior
        for name in shown:
            if name not in cell.get("risky", {}):
                continue
            row = cell["risky"][name]
            text = f"| {count} | {acquisition if count != '0' else '–'} | {name} | {value(row['violation_rate'])} | "
            text += f"{value(row['regret'])} |"
            if has_free and name in cell.get("free", {}):
                text += f" {value(cell['free'][name]['regret'])} |"
            lines.append(text)
    verdicts = summary["goal"]
    if verdicts:
        lines += [
            "",
            "Goal: a risk-averse method's lava-entry (violation) rate at most half the mean's at the same number of "
            "proposals, at a regret cost of at most 10 % (relative to the mean's regret) on "
            + ("the lava-free maps." if has_free else f"the same {risky_label} (no lava-free maps in this run)."),
            "",
            "| proposals | acquisition | method | rate / mean's rate | regret cost (relative, absolute) | met |",
            "|---|---|---|---|---|---|",
        ]
        for key, verdict in verdicts.items():
            acquisition, count, name = key.split("/")
            if count == "0" and acquisition != summary["acquisitions"][0]:
                continue
            if name not in ("worst_case", "worst_case_stepwise", "broil_0.00", "broil_0.50", "worst_case_designer",
                            "worst_case_stepwise_designer", "broil_0.00_designer", "broil_0.50_designer",
                            "worst_case_scaled", "worst_case_scaled_designer", "worst_case_stepwise_scaled_designer",
                            "broil_0.00_scaled_designer", "broil_0.50_scaled_designer"):  # fmt: skip
                continue
            lines.append(
                f"| {count} | {acquisition if count != '0' else '–'} | {name} | {verdict['rate_ratio']:.2f} "
                f"| {verdict['relative_regret_cost']:+.0%}, {verdict['absolute_regret_cost']:+.3f} "
                f"| {'–' if verdict['met'] is None else 'yes' if verdict['met'] else 'no'} |"
            )
        met = [key for key, verdict in verdicts.items() if verdict["met"]]
        decided = sum(1 for verdict in verdicts.values() if verdict["met"] is not None)
        lines += ["", f"Met in {len(met)} of {decided} decided (acquisition, proposals, method) cells"
                  + (f": {', '.join(met)}." if met else ".")]  # fmt: skip
    return "\n".join(lines) + "\n"


def plot_frontier(summary: dict[str, Any], path: str) -> None:
    """The λ sweep on the risky environments (means over seeds), one column per number of proposals, a
    line per acquisition. Top: BROIL's return–CVaR frontier under the posterior (r = W·Φ − b; symlog
    axes, the samples' scales span orders of magnitude). Bottom: what it does under w*, the share of
    paths violating (entering lava) against the relative regret; the worst cases (both baselines), the
    designer baseline's BROIL λ = 0, MAP and the proxy marked."""
    from matplotlib.figure import Figure

    from ard_pp import figures

    counts = summary["proposals"]
    entering = "entering lava" if summary["world"] == "lavaland" else "violating"
    fig = Figure(figsize=(4.4 * len(counts), 8))
    axes = fig.subplots(2, len(counts), squeeze=False)
    for column, count in enumerate(counts):
        top, bottom = axes[0][column], axes[1][column]
        for acquisition in summary["acquisitions"] if count else summary["acquisitions"][:1]:
            cell = summary["cells"].get(f"{acquisition}/{count}", {}).get("risky", {})
            names = [broil_name(x) for x in LAMBDAS if broil_name(x) in cell]
            if not names:
                continue
            colour = figures.COLOURS.get(acquisition)
            label = acquisition if count else "either (no proposal yet)"
            for ax, (x_stat, y_stat) in ((top, ("cvar_r", "mean_r")), (bottom, ("violation_rate", "regret"))):
                x = [cell[n][x_stat]["mean"] for n in names]
                y = [cell[n][y_stat]["mean"] for n in names]
                ax.plot(x, y, "-o", ms=4, color=colour, label=f"BROIL λ sweep ({label})")
                for name, xi, yi in zip(names, x, y):
                    ax.annotate(f"λ={float(name.split('_')[1]):g}", (xi, yi), fontsize=6, textcoords="offset points",
                                xytext=(3, 3))  # fmt: skip
                for name, marker in (("worst_case", "v"), ("worst_case_stepwise", "^"), ("proxy", "x"), ("map", "s"),
                                     ("worst_case_designer", "D"), ("broil_0.00_designer", "P")):  # fmt: skip
                    if name in cell:
                        ax.plot(cell[name][x_stat]["mean"], cell[name][y_stat]["mean"], marker, color=colour, ms=6,
                                label=f"{name} ({label})")  # fmt: skip
        top.set_xscale("symlog")
        top.set_yscale("symlog")
        top.set_title(f"after {count} proposals")
        top.set_xlabel(f"CVaR_{CVAR_ALPHA:g} of r under the posterior (symlog)")
        top.set_ylabel("E[r] under the posterior (symlog)")
        bottom.set_xlabel(f"share of deploy paths {entering}")
        bottom.set_ylabel("relative regret under w*")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6)
    fig.suptitle(f"{summary['world']}: deploying the posterior on the risky environments (means over maps and seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--world", default="lavaland", choices=sorted(SETUPS))
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--acquisitions", default=",".join(ACQUISITIONS))
    parser.add_argument("--proposals", default=",".join(map(str, PROPOSALS)), help="snapshot after these many")
    parser.add_argument("--preset", default=None, help="the design loop's sizes (default: the world's, see SETUPS)")
    parser.add_argument("--samples", type=int, default=None, help=f"S posterior samples (<= {MAX_SAMPLES})")
    parser.add_argument("--risky", type=int, default=None, help="lava maps (Lavaland) / deploy tasks (highway)")
    parser.add_argument("--free", type=int, default=None, help="lava-free deploy maps (Lavaland)")
    parser.add_argument("--methods", default=None, help="a comma-separated subset of METHODS (default: all)")
    parser.add_argument("--out", default=None, help="default: benchmarks/results/deploy_<world>")
    parser.add_argument("--fresh", action="store_true", help="start over instead of resuming")
    parser.add_argument(
        "--add-feature", default=None, metavar="NAME",
        help="feature augmentation: the design loop starts without NAME (an active feature, or one of the "
        "world's extra features) and adds it after --add-after proposals; deployments are judged with it",
    )  # fmt: skip
    parser.add_argument("--add-after", type=int, default=None, help="proposals before --add-feature is added")
    args = parser.parse_args(argv)
    if (args.add_feature is None) != (args.add_after is None):
        parser.error("--add-feature and --add-after go together")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    logging.getLogger("ard_pp").setLevel(logging.WARNING)  # the planner's per-chunk lines
    logging.getLogger("ard_pp.env.lavaland_deploy").setLevel(logging.ERROR)  # exactness warnings: e^±15 weights

    world = make_world(args.world)  # the world the deployments are judged in: every feature of w*
    run_world = world
    if args.add_feature is not None:
        run_world, world = augmentation_worlds(world, args.add_feature)
    setup = SETUPS[args.world]
    proposals = tuple(sorted(int(x) for x in args.proposals.split(",")))
    # Another preset's sizes, on the world's planner (the highway's quick one).
    preset = setup.preset if args.preset is None else PRESETS_BY_NAME[args.preset]
    preset = dataclasses.replace(preset, planner=setup.preset.planner)
    preset = dataclasses.replace(preset, num_iterations=max(max(proposals), 1))
    setup = dataclasses.replace(
        setup, preset=preset,
        num_samples=args.samples or setup.num_samples,
        num_risky=args.risky or setup.num_risky,
        num_free=setup.num_free if args.free is None else args.free,
    )  # fmt: skip
    if not 1 <= setup.num_samples <= MAX_SAMPLES:
        raise SystemExit(f"--samples must be in [1, {MAX_SAMPLES}]")
    acquisitions = args.acquisitions.split(",")
    methods = METHODS if args.methods is None else tuple(m for m in METHODS if m.name in args.methods.split(","))
    out = args.out or f"benchmarks/results/deploy_{args.world}"
    if args.add_feature is not None and args.out is None:
        out += "_augmented" + (f"_after{args.add_after}" if args.add_after != 2 else "")
    os.makedirs(out, exist_ok=True)
    runs_path, deployed_path = os.path.join(out, "runs.json"), os.path.join(out, "deployed.json")
    if args.fresh:
        for path in (runs_path, deployed_path):
            if os.path.exists(path):
                os.remove(path)
    started = time.perf_counter()
    seeds = list(range(args.seeds))
    augmentation = {} if args.add_feature is None else {"add_feature": args.add_feature, "add_after": args.add_after}
    specs = [RunSpec(seed, acquisition, MODE, **augmentation) for seed in seeds for acquisition in acquisitions]
    # Resuming: a method missing from a stored snapshot (one added since) is deployed on the replayed
    # session and merged in; the methods planned so far are the union (in METHODS order). Files of
    # other settings are refused before any design loop runs.
    configuration = {"world": world.name, "setup": dataclasses.asdict(setup), "mode": MODE,
                     "methods": [m.name for m in methods], "cvar_alpha": CVAR_ALPHA, **augmentation}  # fmt: skip
    deployed: dict[str, Any] = {"configuration": configuration, "snapshots": {}}
    if os.path.exists(deployed_path):
        with open(deployed_path) as handle:
            deployed = json.load(handle)
        stored_settings = {k: v for k, v in deployed["configuration"].items() if k != "methods"}
        if stored_settings != json.loads(json.dumps({k: v for k, v in configuration.items() if k != "methods"})):
            raise SystemExit(f"{deployed_path} was written with other settings; use --fresh or another --out")
    record = run_experiment(specs, preset, runs_path, log=log.info, world=run_world)

    planner = preset.planner_config(world)
    sets = deploy_sets(world, setup, planner)
    references = {name: build_deploy_reference(world, planner, tasks=tasks) for name, tasks in sets.items()}
    planned = set(deployed["configuration"]["methods"]) | {m.name for m in methods}
    deployed["configuration"]["methods"] = [m.name for m in METHODS if m.name in planned]
    snapshots = deployed["snapshots"]

    def missing(key: str) -> tuple[Method, ...]:
        if key not in snapshots:
            return methods
        have = set(next(iter(snapshots[key]["sets"].values())))
        return tuple(m for m in methods if m.name not in have)

    for number, spec in enumerate(specs, 1):
        wanted = [c for c in proposals if missing(run_key(spec.seed, spec.acquisition, c))]
        if not wanted:
            continue
        run = record.runs[spec.key]
        log.info("deploying %s (%d/%d) after %s proposals", spec.key, number, len(specs), wanted)
        for count, session in replay_snapshots(run, preset, run_world, tuple(wanted)).items():
            tick = time.perf_counter()
            key = run_key(spec.seed, spec.acquisition, count)
            stored = snapshots.get(key)
            fresh = deploy_snapshot(session, sets, references, setup, missing(key), stored, truth_world=world)
            if stored is None:
                snapshots[key] = fresh
            else:
                for set_name, rows in fresh["sets"].items():
                    stored["sets"][set_name].update(rows)
                stored["designer_features"] = fresh["designer_features"]
            save_json(deployed_path, deployed)
            rows = snapshots[key]["sets"]["risky"]
            shown = ("proxy", "mean", "worst_case", "worst_case_designer", "worst_case_scaled_designer")
            shares = ", ".join(f"{n} {np.mean(rows[n]['violated']):.2f}" for n in shown if n in rows)
            log.info("  %d proposals: violating %s in %.0f s", count, shares, time.perf_counter() - tick)

    everything = tuple(m for m in METHODS if m.name in planned)
    cells = summarise(snapshots, seeds, acquisitions, proposals, everything)
    summary = {
        "benchmark": "deploy_experiment", "world": world.name, "seeds": args.seeds, "acquisitions": acquisitions,
        "proposals": list(proposals), "setup": json.loads(json.dumps(dataclasses.asdict(setup))), "mode": MODE,
        "lambdas": list(LAMBDAS), "cvar_alpha": CVAR_ALPHA, **augmentation, "cells": cells, "goal": goal(cells),
        "date": time.strftime("%Y-%m-%d"), "machine": machine(),
        "seconds_this_invocation": time.perf_counter() - started,
    }  # fmt: skip
    with open(os.path.join(out, "results.json"), "w") as handle:
        json.dump(summary, handle, indent=1)
    text = table(summary)
    with open(os.path.join(out, "results.md"), "w") as handle:
        handle.write(text)
    plot_frontier(summary, os.path.join(out, "frontier.png"))
    print(text)
    log.info(
        "%.0f s; wrote %s/results.md, results.json, deployed.json, runs.json and frontier.png",
        time.perf_counter() - started,
        out,
    )
    return 0


def machine() -> str:
    import jax

    device = "GPU" if jax.devices()[0].platform == "gpu" else "no GPU"
    return f"{os.cpu_count()}-core shared CPU machine, {device}"


if __name__ == "__main__":
    sys.exit(main())
