"""The highway's risk-averse deployment planner (`ard_pp.deploy_mpc`) against the best of the
sample-optimal plans, and its cost against the risk-neutral planner.

The posterior comes from a short simulated design loop on `highway` (seed 0: the paper's two
initial environments, then `--proposals` max-info proposals, each answered by the simulated
designer; K = 1000 normalisers, SIR with 4000 particles and 10 histogram-IMH moves, acquisition 16
candidates x 100 particles). Its S samples are deployed on `--tasks` deploy environments (drawn
with seed 1) under each objective with `plan_deployment` (the world's default planner unless
`--planner`). Per objective:

- `no_worse`: the share of environments whose planned value is >= the best of the S sample-optimal
  plans' (`start_plan`) minus `TOLERANCE` (relative, for float rounding; the solver keeps the start
  where the ascent does not score higher, so this holds by construction);
- `ascent_improved`: the share where the ascent scored strictly higher (solver "gradient");
- `gain`: planned minus best-of-samples value (mean, median, p90), and that gain relative to the
  best-of-samples value's magnitude;
- violations (share of plans with any violation, mean violating steps) of the planned, the
  best-of-samples and the risk-neutral plan (w̄, the samples' mean), and their true returns w*·Φ.

Ablation (the first `--ablation-tasks` environments, worst case and BROIL): the ascent with the
planner's own optimiser and steps, and with half and twice the default's steps.

Timing (`--timing-tasks` environments, `--rounds` rounds after a warm-up, medians): wall and CPU
seconds per environment of `plan_deployment` per objective, of `best_of_samples`, and of the
risk-neutral plan (`plan_trajectories` of w̄ alone), at S in `--timing-samples`, in one process.

    python -m benchmarks.bench_deploy_mpc --out benchmarks/results/bench_deploy_mpc.json
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from typing import Any

import numpy as np

from benchmarks.common import emit, provenance

log = logging.getLogger("bench_deploy_mpc")

TOLERANCE = 1e-9  # relative: planned >= best_of_samples − TOLERANCE·max(1, |best_of_samples|)
OBJECTIVES = {  # name -> DeployObjective arguments
    "worst_case": {"kind": "worst_case"},
    "soft_worst_case": {"kind": "soft_worst_case", "temperature": 1.0},
    "broil": {"kind": "broil", "broil_lambda": 0.5, "cvar_alpha": 0.1},
    "mean": {"kind": "mean"},
    "worst_case_stepwise": {"kind": "worst_case_stepwise"},
}


def posterior_samples(num_samples: int, proposals: int, planner: Any) -> tuple[np.ndarray, dict[str, Any]]:
    """S samples (S, F) of w from a short simulated design loop on the highway, and how it ran."""
    from ard_pp import acquire, design
    from ard_pp.env import make_world
    from ard_pp.infer import SIRConfig
    from ard_pp.model import ModelConfig

    started = time.perf_counter()
    world = make_world("highway")
    config = design.DesignConfig(
        world=world,
        model=ModelConfig(num_normalisers=1000),
        planner=planner,
        inference=SIRConfig(rejuvenation_steps=10),
        acquisition=acquire.AcquisitionConfig(num_candidates=16, num_particles=100),
    )
    session = design.start_session(config, seed=0)
    initial = world.initial_tasks()
    session = design.simulated_update(session, initial[:1])
    session = design.simulated_update(session, initial[1:])
    for _ in range(proposals):
        session = design.simulated_update(session, design.propose(session, "max_info").tasks)
    samples = design.posterior_weight_samples(session, num_samples).astype(np.float32)
    about = {
        "source": "simulated design loop, seed 0: T1, T2, then max-info proposals answered by the simulated designer",
        "proposals": proposals,
        "num_normalisers": 1000,
        "inference": "SIR, 4000 particles, 10 histogram-IMH moves",
        "acquisition": "16 candidates x 100 particles",
        "sd_log_weights": np.log(samples).std(axis=0).tolist(),
        "seconds": time.perf_counter() - started,
    }
    return samples, about


def violation_summary(plans: list[Any]) -> dict[str, float]:
    steps = np.array([sum(plan.violations.values()) for plan in plans], dtype=float)
    return {"any_share": float(np.mean(steps > 0)), "mean_steps": float(np.mean(steps))}


def quality(world: Any, planner: Any, samples: np.ndarray, tasks: np.ndarray) -> dict[str, Any]:
    """Per objective: planned vs best-of-samples values, ascent outcomes, violations, true returns."""
    from ard_pp.deploy import DeployObjective, plan_deployment
    from ard_pp.deploy_mpc import start_plan
    from ard_pp.env import true_weight_vector
    from ard_pp.plan import plan_trajectories

    truth = true_weight_vector(world).astype(np.float64)
    mean_weights = samples.mean(axis=0, keepdims=True)
    neutral = plan_trajectories(np.repeat(mean_weights, len(tasks), axis=0), tasks, planner, world)
    neutral_steps = sum(counts for counts in neutral.violations.values())
    result: dict[str, Any] = {
        "risk_neutral": {
            "any_share": float(np.mean(neutral_steps > 0)),
            "mean_steps": float(np.mean(neutral_steps)),
            "true_return": float(np.mean(neutral.features.astype(np.float64) @ truth)),
        }
    }
    for name, arguments in OBJECTIVES.items():
        objective = DeployObjective(**arguments)  # type: ignore[arg-type]
        starts, plans = [], []
        for task in tasks:
            starts.append(start_plan(world, planner, objective, samples, task))
            plans.append(plan_deployment(world, objective, samples, task, planner))
        start_values = np.array([p.value for p in starts])
        values = np.array([p.value for p in plans])
        gain = values - start_values
        margin = TOLERANCE * np.maximum(1.0, np.abs(start_values))
        result[name] = {
            "objective": arguments,
            "no_worse": float(np.mean(values >= start_values - margin)),
            "ascent_improved": float(np.mean([p.solver == "gradient" for p in plans])),
            "gain_mean": float(np.mean(gain)),
            "gain_median": float(np.median(gain)),
            "gain_p90": float(np.percentile(gain, 90)),
            "relative_gain_median": float(np.median(gain / np.maximum(np.abs(start_values), 1e-12))),
            "best_of_samples_value_median": float(np.median(start_values)),
            "planned_value_median": float(np.median(values)),
            "violations_planned": violation_summary(plans),
            "violations_best_of_samples": violation_summary(starts),
            "true_return_planned": float(np.mean([p.features.astype(np.float64) @ truth for p in plans])),
            "true_return_best_of_samples": float(np.mean([p.features.astype(np.float64) @ truth for p in starts])),
        }
        log.info("%s: no worse %.2f, improved %.2f, gain median %.3g", name, result[name]["no_worse"],
                 result[name]["ascent_improved"], result[name]["gain_median"])  # fmt: skip
    return result


def ablation(world: Any, planner: Any, samples: np.ndarray, tasks: np.ndarray) -> dict[str, Any]:
    """The ascent with other settings, from the same starts: the planner's own optimiser and step count
    (Adam lr 0.1 for the default preset), and `DEFAULT_ASCENT` for half and twice its steps."""
    import optax

    from ard_pp.deploy import DeployObjective
    from ard_pp.deploy_mpc import DEFAULT_ASCENT, Ascent, plan_objective_by_gradient, start_plan

    variants = {
        "default (Adam lr 0.01, cosine, 500 steps)": DEFAULT_ASCENT,
        f"the planner's optimiser, {planner.num_steps} steps": Ascent(planner.optimizer, planner.num_steps),
        "Adam lr 0.01, cosine, 250 steps": Ascent(optax.adam(optax.cosine_decay_schedule(0.01, 250), 0.9, 0.99), 250),
        "Adam lr 0.01, cosine, 1000 steps": Ascent(
            optax.adam(optax.cosine_decay_schedule(0.01, 1000), 0.9, 0.99), 1000
        ),
    }
    result: dict[str, Any] = {}
    for name in ("worst_case", "broil"):
        objective = DeployObjective(**OBJECTIVES[name])  # type: ignore[arg-type]
        starts = np.array([start_plan(world, planner, objective, samples, task).value for task in tasks])
        rows = {}
        for label, ascent in variants.items():
            plans = [plan_objective_by_gradient(world, planner, objective, samples, task, ascent) for task in tasks]
            gain = np.array([plan.value for plan in plans]) - starts
            rows[label] = {
                "ascent_improved": float(np.mean([plan.solver == "gradient" for plan in plans])),
                "gain_mean": float(np.mean(gain)),
                "gain_median": float(np.median(gain)),
            }
        result[name] = rows
    return result


def timing(world: Any, planner: Any, samples: np.ndarray, tasks: np.ndarray, rounds: int) -> dict[str, Any]:
    """Median (over rounds) wall and CPU seconds per environment of each planner on `tasks`, after a
    warm-up. The planners take turns on each environment, so a change of the shared machine's load
    falls on all of them alike; CPU time (all threads) is less disturbed by other processes than wall."""
    from ard_pp.deploy import DeployObjective, best_of_samples, plan_deployment
    from ard_pp.plan import plan_trajectories

    mean_weights = samples.mean(axis=0, keepdims=True)
    runs: dict[str, Any] = {
        "risk_neutral": lambda task: plan_trajectories(mean_weights, task[None], planner, world),
        "best_of_samples": lambda task: best_of_samples(world, DeployObjective("worst_case"), samples, task, planner),
    }
    for name, arguments in OBJECTIVES.items():
        objective = DeployObjective(**arguments)  # type: ignore[arg-type]
        runs[name] = lambda task, objective=objective: plan_deployment(world, objective, samples, task, planner)
    for run in runs.values():  # warm-up: every program compiled before the clock runs
        run(tasks[0])
    wall: dict[str, list[float]] = {name: [] for name in runs}
    cpu: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(rounds):
        totals = {name: [0.0, 0.0] for name in runs}
        for task in tasks:
            for name, run in runs.items():
                started, started_cpu = time.perf_counter(), time.process_time()
                run(task)
                totals[name][0] += time.perf_counter() - started
                totals[name][1] += time.process_time() - started_cpu
        for name, (seconds, cpu_seconds) in totals.items():
            wall[name].append(seconds / len(tasks))
            cpu[name].append(cpu_seconds / len(tasks))
    return {
        "wall": {name: float(np.median(values)) for name, values in wall.items()},
        "cpu": {name: float(np.median(values)) for name, values in cpu.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=100, help="deploy environments for the quality numbers")
    parser.add_argument("--samples", type=int, default=32, help="posterior samples S for the quality numbers")
    parser.add_argument("--proposals", type=int, default=2, help="max-info proposals in the design loop")
    parser.add_argument("--ablation-tasks", type=int, default=30, help="environments for the ascent's settings")
    parser.add_argument("--timing-tasks", type=int, default=10)
    parser.add_argument("--timing-samples", default="16,32,64", help="comma-separated S for the timing")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--planner", default=None, help="one of the highway's presets (default: its default)")
    parser.add_argument("--out", default=None)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    logging.getLogger("ard_pp").setLevel(logging.WARNING)  # not a line per planned batch

    from ard_pp.env import make_world

    world = make_world("highway")
    planner = world.planner_presets[args.planner] if args.planner else world.default_planner
    timing_sizes = [int(size) for size in args.timing_samples.split(",")]
    samples, about = posterior_samples(max([args.samples, *timing_sizes]), args.proposals, planner)
    log.info("posterior in %.1f s", about["seconds"])
    deploy = world.deploy_tasks()
    tasks = deploy[np.random.default_rng(1).choice(len(deploy), args.tasks, replace=False)]
    started = time.perf_counter()
    report: dict[str, Any] = {
        **provenance(),
        "load_average_before": os.getloadavg(),
        "planner": planner.name,
        "posterior": about,
        "tasks": args.tasks,
        "samples": args.samples,
        "tolerance": TOLERANCE,
        "quality": quality(world, planner, samples[: args.samples], tasks),
    }
    report["quality_seconds"] = time.perf_counter() - started
    report["ablation_tasks"] = args.ablation_tasks
    report["ablation"] = ablation(world, planner, samples[: args.samples], tasks[: args.ablation_tasks])
    report["timing"] = {
        "tasks": args.timing_tasks,
        "rounds": args.rounds,
        "seconds_per_environment": {
            str(size): timing(world, planner, samples[:size], tasks[: args.timing_tasks], args.rounds)
            for size in timing_sizes
        },
    }
    report["load_average_after"] = os.getloadavg()

    def table() -> None:
        print(f"{'objective':22s} {'no worse':>8s} {'improved':>8s} {'gain med':>9s} {'rel gain':>8s} {'viol':>5s}")
        for name in OBJECTIVES:
            row = report["quality"][name]
            print(f"{name:22s} {row['no_worse']:8.2f} {row['ascent_improved']:8.2f} {row['gain_median']:9.3g} "
                  f"{row['relative_gain_median']:8.2f} {row['violations_planned']['any_share']:5.2f}")  # fmt: skip
        for size, row in report["timing"]["seconds_per_environment"].items():
            print(f"S={size} wall: " + ", ".join(f"{name} {1e3 * s:.1f} ms" for name, s in row["wall"].items()))
            print(f"S={size} cpu:  " + ", ".join(f"{name} {1e3 * s:.1f} ms" for name, s in row["cpu"].items()))

    emit(report, args.out, args.json, table)


if __name__ == "__main__":
    main()
