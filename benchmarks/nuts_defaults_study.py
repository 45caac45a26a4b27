"""How long and how tight must the default NUTS run be for a posterior a user can trust?

The case (issue 15): the highway world with feature augmentation – a simulated designer (docs/model.md)
gives proxies on T1 and T2 over the 6 base features, the designer adds `speed_over` (old
observations re-scored on their own trajectories, normalisers redrawn in 7 dimensions and
re-planned), then gives a third proxy on a random environment of the candidate set: 7 features, 3 observations,
K = 1000 normalisers, the world's default planner. `--build-data` plans it (about a minute on 2
cores) and stores the data with its reference: importance sampling from the box prior (2^22 draws
by default, in blocks under `lax.map`; its weight ESS is stored too).

Every NUTS setting in CANDIDATES is run on `--seeds` seeds of every case; each run reports max
|mean error| / reference sd over the features, the sd error, divergences, min bulk ESS, max R-hat,
draws per chain and wall and CPU time (compile time separate: a first run of each setting is
timed on its own). The recorded study (benchmarks/results/nuts_defaults_study.json, about 25
minutes on 2 cores) used four designers: the two of tests/test_nuts_defaults.py (case seed 2021 in
joint mode and 7 in independent mode, their data in tests/data/) and two more,

    python -m benchmarks.nuts_defaults_study --build-data /tmp/case_2021_independent.npz
    python -m benchmarks.nuts_defaults_study --build-data /tmp/case_11_joint.npz --case-seed 11 --mode joint
    CASES=tests/data/nuts_augmented_highway_2021_joint.npz,/tmp/case_2021_independent.npz
    CASES=$CASES,tests/data/nuts_augmented_highway_7_independent.npz,/tmp/case_11_joint.npz
    python -m benchmarks.nuts_defaults_study --data $CASES --out benchmarks/results/nuts_defaults_study.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time

import blackjax
import jax
import jax.numpy as jnp
import numpy as np

from ard_pp import diagnostics
from ard_pp.infer import NUTSConfig, infer
from ard_pp.model import ModelConfig, ObservationData, observation_log_likelihoods

SEED = 2021
NUM_NORMALISERS = 1000
ADDED_FEATURE = "speed_over"
MODEL = ModelConfig(num_normalisers=NUM_NORMALISERS)


def build_data(path: str, seed: int = SEED, mode: str = "independent", reference_draws: int = 2**22) -> None:
    """Plan the augmented case and save its `ObservationData`, its importance-sampling reference
    (`importance_reference`) and provenance to `path` (.npz)."""
    from ard_pp.env import make_world, true_weight_vector
    from ard_pp.evidence import add_feature, environment_set, new_evidence, observe, plan_normalisers, simulated_proxy

    world = make_world("highway")
    planner = world.default_planner
    devel = world.devel_tasks()
    model = dataclasses.replace(MODEL, mode=mode)
    rng = np.random.default_rng(seed)
    tasks = np.concatenate([world.initial_tasks(), devel[rng.choice(len(devel), 1, replace=False)]])
    evidence = new_evidence(jax.random.key(seed), world, model, planner)

    def simulated(evidence, task, index):
        environments = environment_set(evidence, task[None])
        evidence = plan_normalisers(evidence, environments)
        true_weights = true_weight_vector(evidence.world)
        proxy = simulated_proxy(jax.random.key(seed + index), evidence, environments, true_weights)
        return observe(evidence, proxy, environments)

    evidence = simulated(evidence, tasks[0], 0)
    evidence = simulated(evidence, tasks[1], 1)
    evidence = add_feature(jax.random.key(seed + 100), evidence, ADDED_FEATURE)
    evidence = simulated(evidence, tasks[2], 2)
    data = evidence.data()
    started = time.perf_counter()
    reference = importance_reference(data, MODEL, reference_draws)
    print(
        f"reference: weight ESS {reference['weight_ess']:.0f} in {time.perf_counter() - started:.0f} s",
        file=sys.stderr,
    )
    np.savez_compressed(
        path,
        reference_mean=reference["mean"],
        reference_sd=reference["sd"],
        reference_weight_ess=np.array(reference["weight_ess"]),
        reference_draws=np.array(reference_draws),
        proxy_features=np.asarray(data.proxy_features, np.float32),
        normaliser_features=np.asarray(data.normaliser_features, np.float32),
        features=np.array(evidence.world.features),
        proxy_weights=np.stack([o.proxy_weights for o in evidence.observations]),
        tasks=tasks,
        planner=np.array(getattr(planner, "name", str(planner))),
        seed=np.array(seed),
        mode=np.array(mode),
    )


def load_data(path: str) -> tuple[ObservationData, tuple[str, ...], dict]:
    """(data, feature names, reference) saved by `build_data`."""
    with np.load(path) as saved:
        proxy = jnp.asarray(saved["proxy_features"])
        data = ObservationData(proxy, jnp.asarray(saved["normaliser_features"]), jnp.ones(proxy.shape[0]))
        reference = {
            "mean": saved["reference_mean"],
            "sd": saved["reference_sd"],
            "weight_ess": float(saved["reference_weight_ess"]),
            "num_draws": int(saved["reference_draws"]),
        }
        return data, tuple(str(f) for f in saved["features"]), reference


def importance_reference(data: ObservationData, model: ModelConfig, num_draws: int, seed: int = 7) -> dict:
    """Posterior mean and sd (F,) by importance sampling from the box prior (weights = likelihood),
    in blocks of 2^16 draws under `lax.map`, accumulated in float64 on the host."""
    num_features = data.proxy_features.shape[-1]
    block = 2**16
    num_blocks = num_draws // block

    @jax.jit
    def block_log_weights(key):
        theta = jax.random.uniform(key, (block, num_features), minval=model.prior_low, maxval=model.prior_high)
        log_weights = jax.vmap(lambda t: jnp.sum(observation_log_likelihoods(t, data, model.beta)))(theta)
        return theta, log_weights

    keys = jax.random.split(jax.random.key(seed), num_blocks)
    theta, log_weights = jax.lax.map(block_log_weights, keys)
    theta = np.asarray(theta, np.float64).reshape(-1, num_features)
    log_weights = np.asarray(log_weights, np.float64).reshape(-1)
    weights = np.exp(log_weights - log_weights.max())
    weights /= weights.sum()
    mean = weights @ theta
    sd = np.sqrt(weights @ (theta - mean) ** 2)
    return {"mean": mean, "sd": sd, "weight_ess": float(1.0 / np.sum(weights**2)), "num_draws": num_draws}


def score_run(posterior, reference: dict) -> dict:
    mean_error = np.abs(posterior.mean() - reference["mean"]) / reference["sd"]
    sd_error = np.abs(posterior.sd() - reference["sd"]) / reference["sd"]
    return {
        "max_mean_error_sd": float(mean_error.max()),
        "mean_error_sd": mean_error.tolist(),
        "max_sd_error_rel": float(sd_error.max()),
        "divergences": int(np.sum(posterior.info["diverging"])),
        "min_ess_bulk": float(np.min(diagnostics.ess_bulk(posterior))),
        "max_rhat": float(np.nanmax(diagnostics.rhat(posterior))),
        "mean_integration_steps": float(np.mean(posterior.info["num_integration_steps"])),
        "draws_per_chain": int(posterior.log_reward_weights.shape[1]),
    }


def study_setting(name: str, settings: NUTSConfig, data, features, reference: dict, seeds: list[int]) -> dict:
    runs, seconds, cpu_seconds = [], [], []
    started = time.perf_counter()
    infer("mcmc", jax.random.key(10_000), data, MODEL, features, settings)  # compiles
    first = time.perf_counter() - started
    for seed in seeds:
        started, started_cpu = time.perf_counter(), time.process_time()
        posterior = infer("mcmc", jax.random.key(seed), data, MODEL, features, settings)
        seconds.append(time.perf_counter() - started)
        cpu_seconds.append(time.process_time() - started_cpu)
        timing = {"seed": seed, "seconds": seconds[-1], "cpu_seconds": cpu_seconds[-1]}
        runs.append(score_run(posterior, reference) | timing)
        print(
            f"  {name} seed {seed}: {runs[-1]['max_mean_error_sd']:.3f} sd, "
            f"{runs[-1]['divergences']} div, ESS {runs[-1]['min_ess_bulk']:.0f}, "
            f"{runs[-1]['draws_per_chain']} draws/chain, {seconds[-1]:.1f} s ({cpu_seconds[-1]:.1f} s CPU)",
            file=sys.stderr,
            flush=True,
        )
    worst = np.array([r["max_mean_error_sd"] for r in runs])
    return {
        "name": name,
        "settings": dataclasses.asdict(settings),
        "compile_s": max(first - float(np.median(seconds)), 0.0),
        "median_seconds": float(np.median(seconds)),
        # The machine is shared: process CPU seconds vary less than wall time.
        "median_cpu_seconds": float(np.median(cpu_seconds)),
        "max_mean_error_sd": float(worst.max()),
        "passes_0.1_sd_every_seed": bool(np.all(worst <= 0.1)),
        "total_divergences": int(sum(r["divergences"] for r in runs)),
        "min_ess_bulk": float(min(r["min_ess_bulk"] for r in runs)),
        "runs": runs,
    }


# The defaults of ard-pp <= 0.1, the same settings with the chains run one after another (what the
# new defaults do on a CPU), and the new defaults.
OLD_DEFAULT = NUTSConfig(
    num_chains=4,
    num_warmup=400,
    num_draws=1000,
    target_acceptance=0.8,
    min_ess=0.0,
    max_draws=1000,
    chain_method="vectorized",
)
CANDIDATES = {
    "old default": OLD_DEFAULT,
    "old default, sequential chains": dataclasses.replace(OLD_DEFAULT, chain_method="auto"),
    "new default": NUTSConfig(),
}


def study_case(path: str, names: list[str], seeds: list[int], recompute_reference: bool, reference_draws: int) -> dict:
    data, features, reference = load_data(path)
    print(f"case {path}", file=sys.stderr, flush=True)
    reference_s, change = None, None
    if recompute_reference:
        started = time.perf_counter()
        stored = reference
        reference = importance_reference(data, MODEL, reference_draws)
        reference_s = time.perf_counter() - started
        change = float(np.max(np.abs(reference["mean"] - stored["mean"]) / stored["sd"]))
    with np.load(path) as saved:
        provenance = {key: saved[key].tolist() for key in ("seed", "mode", "planner", "tasks", "proxy_weights")}
    return {
        "case": {
            "data": path,
            "world": "highway",
            "features": list(features),
            "num_observations": int(data.proxy_features.shape[0]),
            "num_normalisers": NUM_NORMALISERS,
        }
        | provenance,
        "reference": {
            "method": f"importance sampling from the box prior, {reference['num_draws']} draws",
            "seconds": reference_s,
            "change_from_stored_sd": change,
            "weight_ess": reference["weight_ess"],
            "mean": np.asarray(reference["mean"]).tolist(),
            "sd": np.asarray(reference["sd"]).tolist(),
        },
        "settings": [study_setting(n, CANDIDATES[n], data, features, reference, seeds) for n in names],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build-data", default=None, help="plan the case and write its data here (.npz), then stop")
    parser.add_argument("--data", default="tests/data/nuts_augmented_highway_2021_joint.npz", help="comma-separated")
    parser.add_argument("--reference-draws", type=int, default=2**22)
    parser.add_argument("--case-seed", type=int, default=SEED, help="with --build-data: the designer's seed")
    parser.add_argument("--mode", default="independent", help="with --build-data: independent or joint")
    parser.add_argument(
        "--recompute-reference", action="store_true", help="recompute the reference instead of reading the data's"
    )
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--only", default=None, help="comma-separated candidate names to run")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    if args.build_data:
        build_data(args.build_data, args.case_seed, args.mode, args.reference_draws)
        return 0
    seeds = list(range(args.seeds))
    names = args.only.split(",") if args.only else list(CANDIDATES)
    cases = [
        study_case(path, names, seeds, args.recompute_reference, args.reference_draws) for path in args.data.split(",")
    ]
    summary = {
        name: {
            "max_mean_error_sd": max(c["settings"][i]["max_mean_error_sd"] for c in cases),
            "passes_0.1_sd_every_seed_and_case": all(c["settings"][i]["passes_0.1_sd_every_seed"] for c in cases),
            "total_divergences": sum(c["settings"][i]["total_divergences"] for c in cases),
            "min_ess_bulk": min(c["settings"][i]["min_ess_bulk"] for c in cases),
            "median_seconds_each_case": [c["settings"][i]["median_seconds"] for c in cases],
            "median_cpu_seconds_each_case": [c["settings"][i]["median_cpu_seconds"] for c in cases],
        }
        for i, name in enumerate(names)
    }
    report = {
        "seeds": seeds,
        "summary": summary,
        "cases": cases,
        "machine": {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "device": str(jax.devices()[0]),
            "jax": jax.__version__,
            "blackjax": blackjax.__version__,
            "note": "2 cores shared with other jobs: wall times vary; CPU seconds vary less",
        },
    }
    text = json.dumps(report, indent=2)
    if args.out:
        with open(args.out, "w") as handle:
            handle.write(text + "\n")
    if args.json:
        print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
