"""Calibration of the posterior when the designer's rationality β is misspecified: β fixed at the
assumed value against β integrated out (`ModelConfig.beta_prior`), on Lavaland (or `--world
highway`, on its `quick` planner unless `--planner` names another preset).

The simulated designer answers with β_d = factor × the model's assumed β (0.1), factor in
{0.01, 0.1, 1, 10}. Each run gives proxies on the two initial maps, then `--proposals` max-info
proposals answered by the same designer; on the final posterior it records, per feature, whether
the equal-tailed 90 % interval of θ = log w (the interval `ard_pp.diagnostics.summary` reports)
covers log w*, the same for the scale-free centred log weights θ_f − mean_f θ, the mean relative
regret of posterior draws on a deploy sample (`design.evaluate`), and, with β integrated out,
the posterior over the β grid (`design.rationality_posterior`). A fixed and an integrated run of the same
seed share the normalisers and the designer's key stream. Runs are saved to runs.json after each
one and skipped when present, so an interrupted study resumes.

    python -m benchmarks.beta_calibration --seeds 10 --out benchmarks/results/beta_calibration
    python -m benchmarks.beta_calibration --world highway --models fixed,integrated --seeds 5 \
        --out benchmarks/results/beta_calibration_highway
    python -m benchmarks.beta_calibration --summarise-only --out benchmarks/results/beta_calibration
    python -m benchmarks.beta_calibration --check | --write   # the README block
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from typing import Any

import jax
import numpy as np

from . import readme_block

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_OUT = os.path.join(HERE, "results", "beta_calibration")
SCRIPT = "benchmarks/beta_calibration.py"
BEGIN, END = readme_block.markers("beta-calibration", SCRIPT)
ASSUMED_BETA = 0.1
FACTORS = (0.01, 0.1, 1.0, 10.0)
# "replay": β integrated out on the fixed-β run's environments (same proxies), which isolates
# the inference from the proposals the two models make.
# "lognormal": β integrated out under a log-normal prior (sd LOGNORMAL_SD decades) centred on the
# assumed β instead of the log-uniform one, in the design loop.
# "ceiling": β integrated out under a log-uniform prior that stops at the assumed β (the designer
# may be less rational than assumed, never more): the library's default, `BetaPrior()`.
# "oracle": β fixed at the designer's own β (a reference, not an option: nobody knows it), which
# tells how well the model covers w* when β is right, at the same sizes.
MODELS = ("fixed", "integrated", "replay", "lognormal", "ceiling", "oracle")
REFERENCES = ("oracle",)  # not compared with β fixed in the verdict
LOGNORMAL_SD = 1.0
DATE = "2026-12-16"
# The default study's rows made later, on other machines of this kind (runs made since carry their
# own date; a study at other sizes or on another world keeps the date its results file had).
LATER_DATES = {"oracle": "2026-12-22", "ceiling": "2026-12-23"}
LABELS = {
    "fixed": "β fixed",
    "integrated": "β integrated, symmetric grid",
    "replay": "β integrated, fixed run's maps",
    "lognormal": "β integrated, log-normal prior",
    "ceiling": "β integrated, at most the assumed",
    "oracle": "β fixed at the designer's (reference)",
}
MACHINE = "2-core shared CPU machine, no GPU"
WORLD_PLANNERS = {"highway": "quick"}  # the planner preset of a world's study (others: the world's default)


@dataclasses.dataclass(frozen=True)
class Sizes:
    """The study's sizes (recorded in the JSON; a resumed file must have the same)."""

    num_normalisers: int = 1000
    num_sir_particles: int = 2000
    rejuvenation_steps: int = 10
    num_proposal_particles: int = 100
    num_candidates: int = 16
    num_proposals: int = 3
    num_eval_samples: int = 32
    num_deploy_tasks: int = 100
    grid_decades: float = 2.0
    grid_points: int = 9


def beta_prior(sizes: Sizes, model: str) -> Any:
    """The β prior of `model` (None for "fixed" and "oracle")."""
    from ard_pp.model import BetaPrior

    if model in ("fixed", "oracle"):
        return None
    symmetric = {"decades": sizes.grid_decades, "num_points": sizes.grid_points, "decades_above": sizes.grid_decades}
    if model == "lognormal":
        return BetaPrior(**symmetric, shape="log-normal", log10_sd=LOGNORMAL_SD)
    if model == "ceiling":  # the library's default (BetaPrior() at the default sizes)
        return BetaPrior(decades=sizes.grid_decades, num_points=sizes.grid_points, decades_above=0.0)
    return BetaPrior(**symmetric)


def run_key(model: str, factor: float, seed: int) -> str:
    return f"{model}/x{factor:g}/seed{seed}"


def one_run(
    model: str,
    factor: float,
    seed: int,
    sizes: Sizes,
    world: Any,
    reference: Any,
    replay_tasks: list[list[float]] | None = None,
    planner: Any = None,
) -> dict[str, Any]:
    """One design run; returns its record (coverage, regret, the β posterior). With
    `replay_tasks` the proposals are not made but these environments are given, in order; `planner`:
    the world's planner settings (None: its default)."""
    from ard_pp import design
    from ard_pp.acquire import AcquisitionConfig
    from ard_pp.evaluate import true_weights_for
    from ard_pp.infer import SIRConfig
    from ard_pp.model import ModelConfig

    started = time.perf_counter()
    designer_beta = factor * ASSUMED_BETA
    config = design.DesignConfig(
        world=world,
        planner=planner if planner is not None else world.default_planner,
        model=ModelConfig(
            beta=designer_beta if model == "oracle" else ASSUMED_BETA,
            num_normalisers=sizes.num_normalisers,
            beta_prior=beta_prior(sizes, model),
        ),
        inference=SIRConfig(num_particles=sizes.num_sir_particles, rejuvenation_steps=sizes.rejuvenation_steps),
        acquisition=AcquisitionConfig(num_candidates=sizes.num_candidates, num_particles=sizes.num_proposal_particles),
    )
    session = design.start_session(config, seed=seed)
    for task in world.initial_tasks():
        session = design.simulated_update(session, task[None], beta=designer_beta)
    proposed = []
    for index in range(sizes.num_proposals):
        if replay_tasks is None:
            task = design.propose(session, "max_info").tasks[0]
        else:
            task = np.asarray(replay_tasks[index], np.float32)
        proposed.append(task.tolist())
        session = design.simulated_update(session, task[None], beta=designer_beta)
    posterior = session.posterior
    assert posterior is not None
    truth = np.log(true_weights_for(world))
    low, high = posterior.quantiles([0.05, 0.95])
    draws = posterior.resample(jax.random.key(seed), 4000)
    centred = draws - draws.mean(axis=1, keepdims=True)
    centred_low, centred_high = np.quantile(centred, [0.05, 0.95], axis=0)
    centred_truth = truth - truth.mean()
    report = design.evaluate(session, reference, num_samples=sizes.num_eval_samples)
    record: dict[str, Any] = {
        "model": model,
        "factor": factor,
        "seed": seed,
        "designer_beta": designer_beta,
        "features": list(world.features),
        "covered": ((low <= truth) & (truth <= high)).tolist(),
        "interval_low": low.tolist(),
        "interval_high": high.tolist(),
        "posterior_mean": posterior.mean().tolist(),
        "centred_covered": ((centred_low <= centred_truth) & (centred_truth <= centred_high)).tolist(),
        "regret_posterior": report["posterior"].mean_regret,
        "regret_proxy": report["proxy"].mean_regret,
        "proposed_tasks": proposed,
        "proxies": [step.proxy.tolist() for step in session.history],
    }
    if beta_prior(sizes, model) is not None:
        betas, probabilities = design.rationality_posterior(session)
        record["beta_grid"] = betas.tolist()
        record["beta_posterior"] = probabilities.tolist()
        record["beta_posterior_mean_log10_factor"] = float(probabilities @ np.log10(betas / ASSUMED_BETA))
    record["seconds"] = time.perf_counter() - started
    record["date"] = time.strftime("%Y-%m-%d")
    return record


def summarise(runs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Per (factor, model): coverage (per feature and of all features at once), regret, β posterior."""
    cells = []
    for factor in FACTORS:
        for model in MODELS:
            rows = [r for r in runs.values() if r["factor"] == factor and r["model"] == model]
            if not rows:
                continue
            covered = np.array([r["covered"] for r in rows], float)  # (seeds, F)
            centred = np.array([r["centred_covered"] for r in rows], float)
            regret = np.array([r["regret_posterior"] for r in rows])
            newest = max(r.get("date", "") for r in rows)
            widths = np.array([np.subtract(r["interval_high"], r["interval_low"]) for r in rows])
            cell: dict[str, Any] = {
                "factor": factor,
                "model": model,
                "seeds": len(rows),
                "coverage": float(covered.mean()),
                "coverage_per_feature": covered.mean(axis=0).tolist(),
                "coverage_all_features": float(covered.all(axis=1).mean()),
                "centred_coverage": float(centred.mean()),
                "mean_interval_width": float(widths.mean()),
                "regret_mean": float(regret.mean()),
                "regret_se": float(regret.std(ddof=1) / np.sqrt(len(regret))) if len(regret) > 1 else float("nan"),
                "regret_proxy_mean": float(np.mean([r["regret_proxy"] for r in rows])),
                # Runs of several days ran on several machines: the seconds of the newest runs only.
                "seconds_mean": float(np.mean([r["seconds"] for r in rows if r.get("date", "") == newest])),
            }
            if rows[0].get("beta_posterior") is not None:
                cell["beta_posterior_mean"] = np.mean([r["beta_posterior"] for r in rows], axis=0).tolist()
                cell["beta_posterior_mean_log10_factor"] = float(
                    np.mean([r["beta_posterior_mean_log10_factor"] for r in rows])
                )
                cell["beta_grid_factors"] = (np.asarray(rows[0]["beta_grid"]) / ASSUMED_BETA).tolist()
            cells.append(cell)
    by = {(c["factor"], c["model"]): c for c in cells}
    verdicts = {}
    for model in (m for m in MODELS[1:] if m not in REFERENCES):
        holds = [
            by[(f, model)]["coverage"] >= by[(f, "fixed")]["coverage"]
            for f in FACTORS
            if (f, "fixed") in by and (f, model) in by
        ]
        verdicts[model] = bool(holds) and all(holds)
    return {"cells": cells, "coverage_at_least_fixed_everywhere": verdicts}


def table(results: dict[str, Any] | None = None) -> str:
    """The README block from results.json."""
    if results is None:
        with open(os.path.join(DEFAULT_OUT, "results.json")) as handle:
            results = json.load(handle)
    sizes = results["sizes"]
    cells = results["summary"]["cells"]
    seeds = ", ".join(
        f"{min(c['seeds'] for c in cells if c['model'] == model)} ({LABELS[model]})"
        for model in MODELS
        if any(c["model"] == model for c in cells)
    )
    world = results.get("world", "lavaland")  # files from before --world are Lavaland's
    where = "Lavaland" if world == "lavaland" else f"{world} on its `{results['planner']}` planner"
    initial = "the 2 initial maps" if world == "lavaland" else "the world's initial environments"
    lines = [
        BEGIN,
        f"{where}; seeds per cell: {seeds}{' (partial run)' if results.get('partial') else ''}; "
        f"model's assumed β = {ASSUMED_BETA:g}, designer's β = factor × that; "
        f"{sizes['num_proposals']} max-info proposals after {initial}; K = {sizes['num_normalisers']}, "
        f"SIR {sizes['num_sir_particles']} particles + {sizes['rejuvenation_steps']} moves; integrated: "
        f"log-uniform β grid of {sizes['grid_points']} points over ±{sizes['grid_decades']:g} decades "
        f"(at most the assumed: {sizes['grid_points']} points from −{sizes['grid_decades']:g} to 0 decades, "
        "the library's default). "
        f"{results['machine']}, {results['date']}.",
        "",
        "| designer β / assumed | model | coverage of log w* (90 % ETI) | all features covered | "
        "coverage, centred log w* | mean interval width | regret (± se) | E[log10 β/β₀] | "
        "s / run (newest day's runs) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in results["summary"]["cells"]:
        shift = f"{c['beta_posterior_mean_log10_factor']:+.2f}" if "beta_posterior_mean_log10_factor" in c else "–"
        lines.append(
            f"| {c['factor']:g} | {LABELS[c['model']]} | {c['coverage']:.2f} | {c['coverage_all_features']:.2f} | "
            f"{c['centred_coverage']:.2f} | {c['mean_interval_width']:.1f} | "
            f"{c['regret_mean']:.3f} ± {c['regret_se']:.3f} | {shift} | {c['seconds_mean']:.0f} |"
        )
    summary = results["summary"]
    measured = {c["model"] for c in summary["cells"]}
    verdicts = [
        f"{LABELS[model]} **{'yes' if holds else 'no'}**"
        for model, holds in summary["coverage_at_least_fixed_everywhere"].items()
        if model in measured
    ]
    lines += ["", "Coverage of log w* ≥ with β fixed at every level: " + "; ".join(verdicts) + ".", END]
    return "\n".join(lines)


def results_markdown(results: dict[str, Any]) -> str:
    text = table(results).split("\n")[1:-1]
    per_feature = [
        "",
        "Coverage per feature (" + ", ".join(results["features"]) + "):",
        "",
    ]
    for c in results["summary"]["cells"]:
        values = ", ".join(f"{v:.2f}" for v in c["coverage_per_feature"])
        per_feature.append(f"- ×{c['factor']:g} {c['model']}: {values}")
    posterior = ["", "Mean posterior over the β grid (integrated runs), grid factors × β₀:", ""]
    for c in results["summary"]["cells"]:
        if "beta_grid_factors" in c:
            grid = " ".join(f"{f:g}" for f in c["beta_grid_factors"])
            probabilities = " ".join(f"{p:.3f}" for p in c["beta_posterior_mean"])
            posterior.append(f"- {c['model']}, designer ×{c['factor']:g}: grid [{grid}] → p [{probabilities}]")
    return (
        "# β calibration (generated by benchmarks/beta_calibration.py)\n\n"
        + "\n".join(text + per_feature + posterior)
        + "\n"
    )


def is_default_study(sizes: Sizes, world: str) -> bool:
    """The README's study: Lavaland at the default sizes (any number of proposals)."""
    return sizes == Sizes(num_proposals=sizes.num_proposals) and world == "lavaland"


def study_date(out: str, sizes: Sizes, world: str) -> str:
    """When the study's runs without a date of their own were made: the default study's DATE, or
    the date an earlier results file of this study gave (today for a new study)."""
    if is_default_study(sizes, world):
        return DATE
    try:
        with open(os.path.join(out, "results.json")) as handle:
            return str(json.load(handle)["date"])[:10]
    except (OSError, KeyError, ValueError):
        return time.strftime("%Y-%m-%d")


def run_dates(runs: dict[str, dict[str, Any]], undated: str, later: dict[str, str] | None = None) -> str:
    """The dates the runs were made, and which rows each is for when there are several."""
    by_date: dict[str, list[str]] = {}
    for model in MODELS:
        dates = {
            r.get("date") or (later or {}).get(model, undated)
            for r in runs.values()
            if r["model"] == model
        }
        for date in sorted(dates):
            by_date.setdefault(date, []).append(LABELS[model])
    if len(by_date) <= 1:
        return next(iter(by_date), time.strftime("%Y-%m-%d"))
    return "; ".join(f"{date} ({' / '.join(labels)})" for date, labels in sorted(by_date.items()))


def write_results(
    out: str,
    sizes: Sizes,
    runs: dict[str, dict[str, Any]],
    features: list[str],
    partial: bool,
    world: str = "lavaland",
    planner: str | None = None,
) -> None:
    later = LATER_DATES if is_default_study(sizes, world) else None
    date = run_dates(runs, study_date(out, sizes, world), later)
    results = {
        "world": world,
        "planner": planner,
        "date": date,
        "machine": MACHINE,
        "sizes": dataclasses.asdict(sizes),
        "assumed_beta": ASSUMED_BETA,
        "factors": list(FACTORS),
        "features": features,
        "partial": partial,
        "summary": summarise(runs),
        "lognormal_log10_sd": LOGNORMAL_SD,
    }
    with open(os.path.join(out, "results.json"), "w") as handle:
        json.dump(results, handle, indent=1)
    with open(os.path.join(out, "results.md"), "w") as handle:
        handle.write(results_markdown(results))


def runs_file(out: str, model: str) -> str:
    """The design runs (fixed, integrated) and the replays live in two files, so that the two
    kinds can run in two processes."""
    return os.path.join(out, "runs.json" if model in ("fixed", "integrated") else f"{model}_runs.json")


def load_runs(path: str, sizes: Sizes, world: str = "lavaland") -> dict[str, Any]:
    stored: dict[str, Any] = {"sizes": dataclasses.asdict(sizes), "world": world, "runs": {}}
    if os.path.exists(path):
        with open(path) as handle:
            stored = json.load(handle)
        if stored["sizes"] != dataclasses.asdict(sizes):
            raise SystemExit(f"{path} was written with other sizes: {stored['sizes']}; use another --out")
        if stored.get("world", "lavaland") != world:  # files from before --world are Lavaland's
            raise SystemExit(f"{path} was written on world {stored.get('world', 'lavaland')!r}; use another --out")
    return stored


def all_runs(out: str, sizes: Sizes, world: str = "lavaland") -> dict[str, Any]:
    runs: dict[str, Any] = {}
    for model in MODELS:
        runs.update(load_runs(runs_file(out, model), sizes, world)["runs"])
    return runs


def study(args: argparse.Namespace) -> int:
    from ard_pp.env import make_world
    from ard_pp.evaluate import build_deploy_reference

    sizes = Sizes(num_proposals=args.proposals, num_normalisers=args.normalisers, num_sir_particles=args.particles)
    models = tuple(args.models.split(","))
    if not set(models) <= set(MODELS):
        raise SystemExit(f"--models: one or more of {MODELS}, got {args.models!r}")
    factors = tuple(float(f) for f in args.factors.split(","))
    if not set(factors) <= set(FACTORS):
        raise SystemExit(f"--factors: one or more of {FACTORS}, got {args.factors!r}")
    os.makedirs(args.out, exist_ok=True)
    world = make_world(args.world)
    planner_name = args.planner or WORLD_PLANNERS.get(args.world)
    if planner_name is not None and planner_name not in world.planner_presets:
        raise SystemExit(f"--planner: one of {sorted(world.planner_presets)}, got {planner_name!r}")
    planner = world.default_planner if planner_name is None else world.planner_presets[planner_name]
    wanted = [(seed, factor, model) for seed in range(args.seeds) for factor in factors for model in models]
    if not args.summarise_only:
        print(f"planning w* on {sizes.num_deploy_tasks} deploy environments ...", flush=True)
        reference = build_deploy_reference(world, planner, num_tasks=sizes.num_deploy_tasks)
        for number, (seed, factor, model) in enumerate(wanted, 1):
            path = runs_file(args.out, model)
            key = run_key(model, factor, seed)
            if key in load_runs(path, sizes, args.world)["runs"]:
                continue
            replay_tasks = None
            if model == "replay":  # wait for the fixed-β run of the same seed (another process makes it)
                fixed_key = run_key("fixed", factor, seed)
                fixed_file = runs_file(args.out, "fixed")
                while fixed_key not in load_runs(fixed_file, sizes, args.world)["runs"]:
                    time.sleep(20)
                replay_tasks = load_runs(fixed_file, sizes, args.world)["runs"][fixed_key]["proposed_tasks"]
            record = one_run(model, factor, seed, sizes, world, reference, replay_tasks, planner)
            stored = load_runs(path, sizes, args.world)
            stored["runs"][key] = record
            temporary = path + ".tmp"
            with open(temporary, "w") as handle:
                json.dump(stored, handle)
            os.replace(temporary, path)  # atomic: an interruption never leaves half a file
            print(
                f"[{time.strftime('%H:%M:%S')}] {number}/{len(wanted)} {key}: covered {sum(record['covered'])}/"
                f"{len(record['covered'])}, regret {record['regret_posterior']:.3f}, {record['seconds']:.0f} s",
                flush=True,
            )
    runs = all_runs(args.out, sizes, args.world)
    everything = {run_key(m, f, s) for s in range(args.seeds) for f in factors for m in models}  # what was asked
    partial = not everything <= set(runs)
    write_results(args.out, sizes, runs, list(world.features), partial, args.world, planner_name)
    print(open(os.path.join(args.out, "results.md")).read())
    return 0


BOXES = ((-15.0, 15.0), (-25.0, 25.0), (-8.0, 8.0))


def box_check(out: str, sizes: Sizes) -> dict[str, Any]:
    """The posterior over β on the maps of the fixed-β runs of seed 0 (designer ×10 and ×0.01),
    inferred (SMC, 2000 particles) under three prior boxes on θ: β is identified only through the
    box, so its posterior moves with it. Writes box_check.json."""
    from ard_pp import design
    from ard_pp.env import make_world
    from ard_pp.infer import SMCConfig, infer
    from ard_pp.model import ModelConfig, beta_posterior

    world = make_world("lavaland")
    runs = load_runs(runs_file(out, "fixed"), sizes)["runs"]
    rows = []
    for factor in (10.0, 0.01):
        run = runs[run_key("fixed", factor, 0)]
        config = design.DesignConfig(world=world, model=ModelConfig(num_normalisers=sizes.num_normalisers))
        session = design.start_session(config, seed=0)
        tasks = list(world.initial_tasks()) + [np.asarray(t, np.float32) for t in run["proposed_tasks"]]
        for task in tasks:  # the fixed-β run's proxies: the same seed, maps and designer
            session = design.simulated_update(session, np.asarray(task)[None], beta=factor * ASSUMED_BETA)
        data = session.evidence.data()
        for low, high in BOXES:
            model = ModelConfig(
                num_normalisers=sizes.num_normalisers,
                prior_low=low,
                prior_high=high,
                beta_prior=beta_prior(sizes, "integrated"),
            )
            posterior = infer("smc", jax.random.key(0), data, model, world.features, SMCConfig(num_particles=2000))
            probabilities = np.asarray(
                beta_posterior(
                    jax.numpy.asarray(posterior.log_reward_weights.reshape(-1, len(world.features))),
                    jax.numpy.asarray(posterior.log_importance_weights.reshape(-1)),
                    data,
                    model,
                )
            )
            shift = float(probabilities @ model.beta_prior.exponents())  # type: ignore[union-attr]
            rows.append(
                {
                    "factor": factor,
                    "box": [low, high],
                    "beta_posterior": probabilities.tolist(),
                    "mean_log10_factor": shift,
                }
            )
            print(f"designer ×{factor:g}, box ({low:g}, {high:g}): E[log10 β/β₀] = {shift:+.2f}", flush=True)
    result = {"date": DATE, "machine": MACHINE, "seed": 0, "rows": rows}
    with open(os.path.join(out, "box_check.json"), "w") as handle:
        json.dump(result, handle, indent=1)
    return result


def main() -> int:
    if "--check" in sys.argv or "--write" in sys.argv:
        return readme_block.main(BEGIN, END, table, "the README's β calibration block", SCRIPT)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--world", default="lavaland", choices=("lavaland", "highway"))
    parser.add_argument("--planner", default=None, help="a planner preset of the world (highway default: quick)")
    parser.add_argument("--proposals", type=int, default=Sizes.num_proposals)
    parser.add_argument("--out", default=DEFAULT_OUT)
    parser.add_argument("--models", default=",".join(MODELS), help=f"which of {MODELS} to run")
    parser.add_argument("--factors", default=",".join(f"{f:g}" for f in FACTORS), help="designer β / assumed")
    parser.add_argument("--normalisers", type=int, default=Sizes.num_normalisers, help="K (another --out)")
    parser.add_argument("--particles", type=int, default=Sizes.num_sir_particles, help="SIR's (another --out)")
    parser.add_argument("--summarise-only", action="store_true", help="rewrite results from the runs files")
    parser.add_argument("--box-check", action="store_true", help="the β posterior under three prior boxes")
    args = parser.parse_args()
    if args.box_check:
        box_check(
            args.out,
            Sizes(num_proposals=args.proposals, num_normalisers=args.normalisers, num_sir_particles=args.particles),
        )
        return 0
    return study(args)


if __name__ == "__main__":
    sys.exit(main())
