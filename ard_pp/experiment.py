"""Assisted design runs with the simulated designer (docs/model.md), recorded iteration by iteration.

A *run* is one (seed, acquisition, mode) on one world: proxies on the world's initial
environments, then at each iteration an evaluation on the deploy sample, a proposal, its edge-case
ratio, and the designer's proxy on the proposed environment. Runs are written to a JSON file after every iteration; an
interrupted file is resumed by replaying the recorded environments (the simulated designer is
seeded, so the replayed session is the one that was interrupted) and carrying on. All planning
runs on the `executor` given (`ard_pp.executors`; a fresh `LocalExecutor()` when omitted).

A run may grow its world mid-design (`RunSpec.add_feature`, feature augmentation, docs/model.md):
the designer starts without a feature, as one who forgot it, and adds it after `add_after`
proposals; from then on the simulated designer weighs it too. Each iteration's regret is under w*
on the features active at that iteration (the feature's weight in w* counts only once it is added).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ard_pp import design
from ard_pp.acquire import AcquisitionConfig
from ard_pp.env import default_world
from ard_pp.env.base import World
from ard_pp.evaluate import DeployReference, build_deploy_reference, evaluate_weights
from ard_pp.executors import Executor
from ard_pp.infer import SIRConfig
from ard_pp.model import BetaPrior, ModelConfig


@dataclass(frozen=True)
class ExperimentPreset:
    """Sizes of an experiment.

    Attributes:
      num_normalisers: K.
      num_particles, num_candidates: N_p and N_cand of max-info.
      num_eval_samples: posterior draws evaluated per iteration.
      num_deploy_tasks: the deploy sample's size.
      num_iterations: proposals per run (after the initial environments).
      num_sir_particles, rejuvenation_steps: the SIR backend's settings.
      planner: the name of one of the world's planner presets (None: the world's default planner;
        on the highway the default is the `screened-4x120` preset).
    """

    name: str
    num_normalisers: int
    num_particles: int
    num_candidates: int
    num_eval_samples: int
    num_deploy_tasks: int
    num_iterations: int
    num_sir_particles: int = 4000
    rejuvenation_steps: int = 10
    planner: str | None = None

    def planner_config(self, world: World | None = None) -> Any:
        """The planner settings this preset names on `world` (the default world when None)."""
        world = world if world is not None else default_world()
        if self.planner is None:
            return world.default_planner
        presets = world.planner_presets
        if self.planner not in presets:
            known = sorted(presets)
            raise ValueError(f"unknown planner preset {self.planner!r} on world {world.name!r}; known: {known}")
        return presets[self.planner]


PRESETS_BY_NAME = {
    "paper": ExperimentPreset("paper", 3000, 500, 64, 64, 500, 10),
    "reduced": ExperimentPreset("reduced", 1000, 100, 16, 16, 100, 8),
    "demo": ExperimentPreset("demo", 1000, 100, 32, 16, 100, 6),
    "tiny": ExperimentPreset("tiny", 100, 16, 4, 4, 12, 2, num_sir_particles=500, rejuvenation_steps=2),
    # The IRD story on Lavaland (benchmarks/lavaland_ird.py): exact planning is cheap, so the
    # proposal and evaluation sizes sit between the reduced and the paper's.
    "ird": ExperimentPreset("ird", 1000, 250, 32, 32, 250, 8),
}


@dataclass(frozen=True)
class RunSpec:
    """One run of an experiment.

    Attributes:
      add_feature: None, or one of the run world's `extra_features`, added by `design.add_feature`
        once `add_after` proposals have been answered (before the next evaluation and proposal).
    """

    seed: int
    acquisition: str
    mode: str
    add_feature: str | None = None
    add_after: int = 0

    def __post_init__(self) -> None:
        if self.add_feature is None and self.add_after:
            raise ValueError("add_after is set but add_feature is not")
        if self.add_after < 0:
            raise ValueError(f"add_after must be >= 0, got {self.add_after}")

    @property
    def key(self) -> str:
        base = f"{self.mode}/{self.acquisition}/seed{self.seed}"
        return base if self.add_feature is None else f"{base}/+{self.add_feature}@{self.add_after}"

    def augmented(
        self, session: design.DesignSession, proposals: int, executor: Executor | None = None
    ) -> design.DesignSession:
        """`session` after `proposals` answered proposals: with the feature added when this is the
        spec's moment for it (re-scored evidence, new normalisers, the posterior inferred afresh)."""
        if self.add_feature is None or proposals != self.add_after:
            return session
        return design.add_feature(session, self.add_feature, executor=executor)


@dataclass
class ExperimentRecord:
    """Everything recorded so far; serialisable to JSON."""

    preset: dict[str, Any]
    runs: dict[str, dict[str, Any]] = field(default_factory=dict)
    world: str = "highway"  # files written before worlds were pluggable are highway runs

    def to_json(self) -> str:
        return json.dumps({"preset": self.preset, "world": self.world, "runs": self.runs}, indent=1)

    @staticmethod
    def load(path: str) -> ExperimentRecord:
        with open(path) as handle:
            data = json.load(handle)
        return ExperimentRecord(preset=data["preset"], runs=data["runs"], world=data.get("world", "highway"))


def design_config(
    preset: ExperimentPreset, mode: str, world: World | None = None, beta_prior: BetaPrior | None = None
) -> design.DesignConfig:
    """The session settings of a run; `beta_prior` integrates the model's β out (None: β fixed)."""
    world = world if world is not None else default_world()
    return design.DesignConfig(
        world=world,
        model=ModelConfig(num_normalisers=preset.num_normalisers, mode=mode, beta_prior=beta_prior),
        planner=preset.planner_config(world),
        inference=SIRConfig(num_particles=preset.num_sir_particles, rejuvenation_steps=preset.rejuvenation_steps),
        acquisition=AcquisitionConfig(num_candidates=preset.num_candidates, num_particles=preset.num_particles),
    )


def _evaluate(
    session: design.DesignSession, reference: DeployReference, preset: ExperimentPreset, executor: Executor | None
) -> dict[str, Any]:
    report = design.evaluate(session, reference, num_samples=preset.num_eval_samples, executor=executor)
    return {
        "regret_posterior": report["posterior"].mean_regret,
        "regret_proxy": report["proxy"].mean_regret,
        "violations_posterior": report["posterior"].violations,
        "violations_proxy": report["proxy"].violations,
    }


def _edge_case_ratio(
    session: design.DesignSession,
    task: NDArray[np.float32],
    deploy_regret: float,
    preset: ExperimentPreset,
    executor: Executor | None,
) -> float:
    samples = design.posterior_weight_samples(session, preset.num_eval_samples)
    world, planner = session.world, session.config.planner
    on_task = build_deploy_reference(world, planner, tasks=task[None], executor=executor)
    regret = evaluate_weights(samples, on_task, world, planner, executor=executor).mean_regret
    return float(regret / max(deploy_regret, 1e-12))


def _posterior_summary(session: design.DesignSession) -> dict[str, list[float]]:
    """The posterior's mean and sd of log w, as recorded per iteration."""
    if session.posterior is None:  # unreachable in a run: it starts with updates on the initial environments
        raise ValueError("no posterior yet: the world has no initial environments to start a run from")
    return {
        "posterior_mean_log_weights": session.posterior.mean().tolist(),
        "posterior_sd_log_weights": session.posterior.sd().tolist(),
    }


def recording_machine() -> dict[str, Any]:
    """The device and CPU a run was recorded on (stored with each complete run: its seconds mean
    nothing without them)."""
    import jax

    return {
        "device": str(jax.devices()[0]),
        "cpu_count": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
    }


def run_one(
    spec: RunSpec,
    preset: ExperimentPreset,
    reference: DeployReference,
    previous: dict[str, Any] | None = None,
    on_iteration: Callable[[dict[str, Any]], None] | None = None,
    world: World | None = None,
    executor: Executor | None = None,
    designer_beta: float = 0.1,
    beta_prior: BetaPrior | None = None,
) -> dict[str, Any]:
    """One run on `world` (the default world when None), continuing `previous` (a partial record
    of the same run) when given, planning on `executor`; the simulated designer answers with
    rationality `designer_beta` (the model's assumed β is ModelConfig's, 0.1), and the model
    integrates β out over `beta_prior` when given.

    Returns:
      {"spec": ..., "iterations": [...], "complete": bool, and once complete "final" and "machine"};
      `on_iteration` gets it after each step. Each iteration row holds the regrets, violations, the
      posterior's mean and sd of log w, the designer's latest proxy, the proposal, its edge-case
      ratio and its seconds.
    """
    config = design_config(preset, spec.mode, world, beta_prior)
    if spec.add_feature is not None and spec.add_feature not in config.world.extra_features:
        raise ValueError(
            f"world {config.world.name!r} cannot add {spec.add_feature!r}; "
            f"its extra features: {config.world.extra_features}"
        )
    if spec.add_after > preset.num_iterations:
        raise ValueError(f"add_after {spec.add_after} is beyond the run's {preset.num_iterations} proposals")
    session = design.start_session(config, seed=spec.seed)
    for task in config.world.initial_tasks():
        session = design.simulated_update(session, task[None], beta=designer_beta, executor=executor)
    record: dict[str, Any] = previous or {"spec": dataclasses.asdict(spec), "iterations": [], "complete": False}
    # Replay what was recorded: the proposals' environments, answered by the seeded designer.
    for answered, iteration in enumerate(record["iterations"]):
        session = spec.augmented(session, answered, executor)
        proposed = np.asarray(iteration["proposed_task"], np.float32)[None]
        session = design.simulated_update(session, proposed, beta=designer_beta, executor=executor)

    references = {config.world.features: reference}

    def reference_for(session: design.DesignSession) -> DeployReference:
        """w*'s plans on the session's active features (planned again once, when a feature is added)."""
        features = session.world.features
        if features not in references:
            references[features] = build_deploy_reference(
                session.world, config.planner, tasks=reference.tasks, executor=executor
            )
        return references[features]

    for index in range(len(record["iterations"]), preset.num_iterations):
        started = time.perf_counter()
        session = spec.augmented(session, index, executor)
        evaluated = _evaluate(session, reference_for(session), preset, executor)
        row = {"iteration": index, "features": list(session.world.features), **evaluated, **_posterior_summary(session)}
        row["proxy"] = session.history[-1].proxy.tolist()
        proposal = design.propose(session, spec.acquisition, executor=executor)
        task = proposal.tasks[0]
        row["proposed_task"] = task.tolist()
        row["proposal_score"] = float(proposal.scores[0])
        row["proposal_standard_error"] = float(proposal.standard_errors[0])
        row["edge_case_ratio"] = _edge_case_ratio(session, task, row["regret_posterior"], preset, executor)
        session = design.simulated_update(session, task[None], beta=designer_beta, executor=executor)
        row["seconds"] = time.perf_counter() - started
        record["iterations"].append(row)
        if on_iteration is not None:
            on_iteration(record)
    session = spec.augmented(session, preset.num_iterations, executor)
    final = {**_evaluate(session, reference_for(session), preset, executor), **_posterior_summary(session)}
    record["final"] = final
    record["machine"] = recording_machine()
    record["complete"] = True
    if on_iteration is not None:
        on_iteration(record)
    return record


def run_experiment(
    specs: list[RunSpec],
    preset: ExperimentPreset,
    path: str,
    resume: bool = True,
    log: Callable[[str], None] = print,
    world: World | None = None,
    executor: Executor | None = None,
    designer_beta: float = 0.1,
    beta_prior: BetaPrior | None = None,
) -> ExperimentRecord:
    """Run every spec on `world` (the default world when None), planning on `executor`, writing
    `path` (JSON) after each iteration; resume from it when it exists. `designer_beta` and
    `beta_prior` go to `run_one`; they are not recorded in the file, so give each pair its own."""
    world = world if world is not None else default_world()
    record = ExperimentRecord(preset=dataclasses.asdict(preset), world=world.name)
    if resume and os.path.exists(path):
        record = ExperimentRecord.load(path)
        if record.preset != dataclasses.asdict(preset):
            raise ValueError(f"{path} was written with preset {record.preset['name']!r} sizes; use a new file")
        if record.world != world.name:
            raise ValueError(f"{path} was written on world {record.world!r}, not {world.name!r}; use a new file")
        done = sum(1 for r in record.runs.values() if r.get("complete"))
        log(f"resuming {path}: {done} complete run(s), {len(record.runs) - done} partial")

    def save(run: dict[str, Any]) -> None:
        record.runs[RunSpec(**run["spec"]).key] = run
        temporary = path + ".tmp"
        with open(temporary, "w") as handle:
            handle.write(record.to_json())
        os.replace(temporary, path)  # atomic: an interruption never leaves half a file

    log(f"planning w* on {preset.num_deploy_tasks} deploy environments of world {world.name!r} ...")
    reference = build_deploy_reference(
        world, preset.planner_config(world), num_tasks=preset.num_deploy_tasks, executor=executor
    )
    for number, spec in enumerate(specs, 1):
        previous = record.runs.get(spec.key)
        if previous is not None and previous.get("complete"):
            continue
        started = time.perf_counter()

        def progress(run: dict[str, Any], spec: RunSpec = spec) -> None:
            save(run)
            if run["iterations"] and not run.get("final"):
                last = run["iterations"][-1]
                log(
                    f"  {spec.key:<32} iteration {last['iteration'] + 1}/{preset.num_iterations}: "
                    f"regret {last['regret_posterior']:.3f} (proxy {last['regret_proxy']:.3f}), "
                    f"score {last['proposal_score']:.3f}, edge-case ratio {last['edge_case_ratio']:.2f}"
                )

        log(f"run {number}/{len(specs)}: {spec.key}")
        run_one(
            spec,
            preset,
            reference,
            previous,
            on_iteration=progress,
            world=world,
            executor=executor,
            designer_beta=designer_beta,
            beta_prior=beta_prior,
        )
        log(f"  done in {time.perf_counter() - started:.0f} s")
    return record
