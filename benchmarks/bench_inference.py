"""SIR vs SMC vs MCMC on the highway world, against a long reference posterior.

A simulated designer (SPEC §4) gives proxies on T1, T2 and then fixed random devel environments.
After 2, 5 and 10 observations every backend is run and compared with a long, multi-chain NUTS
reference (its R-hat is reported): error of the posterior mean and sd per feature in units of the
reference sd, the energy distance between the two (standardised by the reference sd), wall time
with compile time separate, and ESS per second. The belief-update time of a new observation
(normaliser planning included) is measured for SIR and SMC.

    python benchmarks/bench_inference.py --quick          # a few minutes
    python benchmarks/bench_inference.py --json --out benchmarks/results/bench_inference.json
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import jax
import numpy as np
from common import add_planner_arguments, emit, planner_from_args

from ard_pp import diagnostics
from ard_pp.env.highway import INITIAL_TASKS, TRUE_WEIGHTS, HighwayWorld
from ard_pp.evidence import environment_set, new_evidence, observe, plan_normalisers, simulated_proxy
from ard_pp.infer import NUTSSettings, RWMSettings, SIRSettings, SMCSettings, infer
from ard_pp.model import ModelConfig

SEED = 2021


def backends(quick: bool) -> dict[str, tuple[str, object]]:
    scale = 1 if not quick else 0.5
    return {
        "sir": ("sir", SIRSettings(num_particles=int(8000 * scale))),
        "sir+rejuvenation": ("sir", SIRSettings(num_particles=int(4000 * scale), rejuvenation_steps=20)),
        "smc-rmh": ("smc", SMCSettings(num_particles=int(4000 * scale), num_mcmc_steps=10)),
        "smc-imh": ("smc", SMCSettings(num_particles=int(4000 * scale), kernel="imh", num_mcmc_steps=5)),
        "smc-hmc": ("smc", SMCSettings(num_particles=int(2000 * scale), kernel="hmc", num_mcmc_steps=5)),
        "nuts": ("mcmc", NUTSSettings(num_chains=4, num_warmup=400, num_draws=int(1000 * scale))),
        "rwm-original": ("rwm", RWMSettings()),
    }


def reference_settings(quick: bool) -> NUTSSettings:
    return NUTSSettings(num_chains=8, num_warmup=600, num_draws=1500 if quick else 4000)


def equal_weight_draws(posterior, num: int, seed: int) -> np.ndarray:
    return posterior.resample(jax.random.key(seed), num)


def energy_distance(x: np.ndarray, y: np.ndarray) -> float:
    """Energy distance between two samples (n, F) and (m, F)."""

    def mean_distance(a, b):
        return float(np.mean(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)))

    return 2 * mean_distance(x, y) - mean_distance(x, x) - mean_distance(y, y)


def timed_infer(backend, settings, data, model, features, key, previous=None):
    """(posterior, first-call seconds, steady seconds): the first call compiles."""
    started = time.perf_counter()
    infer(backend, key, data, model, features, settings, previous)
    first = time.perf_counter() - started
    started = time.perf_counter()
    posterior = infer(backend, key, data, model, features, settings, previous)
    steady = time.perf_counter() - started
    return posterior, max(first - steady, 0.0), steady


def gather_evidence(world, model, planner, num_observations: int, progress: bool):
    """Evidence snapshots after each simulated observation (independent mode: newest env only)."""
    devel = world.devel_tasks()
    rng = np.random.default_rng(SEED)
    tasks = np.concatenate([INITIAL_TASKS, devel[rng.choice(len(devel), num_observations, replace=False)]])
    evidence = new_evidence(jax.random.key(SEED), world, model, planner)
    snapshots = []
    for i in range(num_observations):
        environments = environment_set(evidence, tasks[i : i + 1])
        evidence = plan_normalisers(evidence, environments)
        proxy = simulated_proxy(jax.random.key(SEED + i), evidence, environments, TRUE_WEIGHTS)
        evidence = observe(evidence, proxy, environments)
        snapshots.append(evidence)
        if progress:
            print(f"  observation {i + 1}/{num_observations} gathered", file=sys.stderr, flush=True)
    return snapshots, tasks


def update_time(snapshots, tasks, backend: str, settings, model, features) -> dict:
    """Seconds to take in the next observation: plan its environment for the normalisers and the
    proxy, then update the belief (SIR from the previous posterior, SMC from scratch)."""
    base = snapshots[1]
    previous = infer(backend, jax.random.key(0), base.data(), model, features, settings)
    # Warm the compiled planner and sampler at the bucket sizes the update uses.
    infer(backend, jax.random.key(1), snapshots[2].data(), model, features, settings, previous)
    started = time.perf_counter()
    environments = environment_set(base, tasks[5:6])
    evidence = plan_normalisers(base, environments)
    proxy = simulated_proxy(jax.random.key(99), evidence, environments, TRUE_WEIGHTS)
    evidence = observe(evidence, proxy, environments)
    planned = time.perf_counter() - started
    infer(backend, jax.random.key(2), evidence.data(), model, features, settings, previous)
    total = time.perf_counter() - started
    return {"seconds": total, "planning_seconds": planned, "inference_seconds": total - planned}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller runs, a few minutes in all")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--out", default=None, help="write the JSON here")
    parser.add_argument("--plot", default=None, help="write the error plot here (PNG)")
    parser.add_argument("--normalisers", type=int, default=3000)
    parser.add_argument("--checkpoints", default="2,5,10")
    add_planner_arguments(parser)
    args = parser.parse_args()
    planner = planner_from_args(args)
    checkpoints = [int(c) for c in args.checkpoints.split(",")]

    world = HighwayWorld()
    model = ModelConfig(num_normalisers=args.normalisers)
    features = world.features
    log = lambda message: print(message, file=sys.stderr, flush=True)  # noqa: E731

    log(f"gathering {max(checkpoints)} simulated observations (K = {args.normalisers}) ...")
    started = time.perf_counter()
    snapshots, tasks = gather_evidence(world, model, planner, max(checkpoints), progress=True)
    gathering_s = time.perf_counter() - started

    rows = []
    for n in checkpoints:
        data = snapshots[n - 1].data()
        log(f"[{n} observations] reference ...")
        reference, _, reference_s = timed_infer(
            "mcmc", reference_settings(args.quick), data, model, features, jax.random.key(7)
        )
        ref_mean, ref_sd = reference.mean(), reference.sd()
        ref_rhat = diagnostics.rhat(reference)
        ref_draws = equal_weight_draws(reference, 1500, 0)
        for name, (backend, settings) in backends(args.quick).items():
            log(f"[{n} observations] {name} ...")
            try:
                posterior, compile_s, steady_s = timed_infer(
                    backend, settings, data, model, features, jax.random.key(n)
                )
            except Exception as error:  # report honestly, keep going
                rows.append({"observations": n, "backend": name, "error": repr(error)})
                continue
            ess = (
                diagnostics.particle_ess(posterior)
                if diagnostics.is_particle_set(posterior)
                else float(np.min(diagnostics.ess_bulk(posterior)))
            )
            mean_error = np.abs(posterior.mean() - ref_mean) / ref_sd
            sd_error = np.abs(posterior.sd() - ref_sd) / ref_sd
            draws = equal_weight_draws(posterior, 1500, 1)
            rows.append(
                {
                    "observations": n,
                    "backend": name,
                    "mean_error_sd": mean_error.tolist(),
                    "max_mean_error_sd": float(mean_error.max()),
                    "sd_error_rel": sd_error.tolist(),
                    "max_sd_error_rel": float(sd_error.max()),
                    "energy_distance": energy_distance(draws / ref_sd, ref_draws / ref_sd),
                    "compile_s": compile_s,
                    "seconds": steady_s,
                    "ess": ess,
                    "ess_per_s": ess / steady_s,
                    "reaches_reference_accuracy": bool(mean_error.max() <= 0.1),
                    "warnings": diagnostics.warnings(posterior),
                }
            )
        rows.append(
            {
                "observations": n,
                "backend": "reference-nuts",
                "seconds": reference_s,
                "max_rhat": float(np.nanmax(ref_rhat)),
                "reference_sd": ref_sd.tolist(),
                "reference_mean": ref_mean.tolist(),
            }
        )

    log("belief-update time of a new observation ...")
    updates = {
        name: update_time(snapshots, tasks, backend, settings, model, features)
        for name, (backend, settings) in backends(args.quick).items()
        if backend in ("sir", "smc")
    }

    # The headline comparison: fastest accurate SMC/NUTS run vs the original's random-walk MH.
    ratios = {}
    for n in checkpoints:
        at_n = [r for r in rows if r["observations"] == n and "error" not in r and r["backend"] != "reference-nuts"]
        original = next((r for r in at_n if r["backend"] == "rwm-original"), None)
        accurate = [r for r in at_n if r["backend"].startswith(("smc", "nuts")) and r["reaches_reference_accuracy"]]
        if original and accurate:
            fastest = min(accurate, key=lambda r: r["seconds"])
            ratios[str(n)] = {
                "fastest_accurate": fastest["backend"],
                "seconds": fastest["seconds"],
                "rwm_original_seconds": original["seconds"],
                "rwm_original_accurate": original["reaches_reference_accuracy"],
                "speedup_vs_rwm": original["seconds"] / fastest["seconds"],
            }
        else:
            ratios[str(n)] = {"fastest_accurate": None}

    report = {
        "benchmark": "inference",
        "quick": args.quick,
        "num_normalisers": args.normalisers,
        "planner": planner.name,
        "mode": model.mode,
        "beta": model.beta,
        "gathering_seconds": gathering_s,
        "rows": rows,
        "update_seconds": updates,
        "accurate_vs_rwm": ratios,
        "machine": {"device": str(jax.devices()[0]), "cpu_count": os.cpu_count()},
        "versions": {"python": platform.python_version(), "jax": jax.__version__},
        "date": time.strftime("%Y-%m-%d"),
    }
    if args.plot:
        plot(rows, checkpoints, args.plot)
    emit(report, args.out, args.json, lambda: print_table(rows, updates, ratios))
    return 0


def print_table(rows, updates, ratios) -> None:
    print(
        f"{'obs':>3} {'backend':<18} {'max |Δmean|/sd':>15} {'max |Δsd|/sd':>13} {'energy':>8} "
        f"{'seconds':>8} {'compile':>8} {'ESS/s':>9}"
    )
    for r in rows:
        if "error" in r:
            print(f"{r['observations']:>3} {r['backend']:<18} FAILED: {r['error'][:60]}")
        elif r["backend"] == "reference-nuts":
            print(
                f"{r['observations']:>3} {'reference (NUTS)':<18} {'':>15} {'':>13} {'':>8} {r['seconds']:>8.1f}"
                f"   max R-hat {r['max_rhat']:.3f}"
            )
        else:
            print(
                f"{r['observations']:>3} {r['backend']:<18} {r['max_mean_error_sd']:>15.3f} "
                f"{r['max_sd_error_rel']:>13.3f} "
                f"{r['energy_distance']:>8.3f} {r['seconds']:>8.2f} {r['compile_s']:>8.1f} {r['ess_per_s']:>9.0f}"
            )
    for name, u in updates.items():
        print(
            f"update with a new observation, {name}: {u['seconds']:.2f} s "
            f"(planning {u['planning_seconds']:.2f} s, inference {u['inference_seconds']:.2f} s)"
        )
    for n, r in ratios.items():
        if r.get("fastest_accurate"):
            verdict = "reached" if r["rwm_original_accurate"] else "did not reach"
            print(
                f"{n} observations: fastest SMC/NUTS within 0.1 reference sd: {r['fastest_accurate']} in "
                f"{r['seconds']:.2f} s; the original RWM took {r['rwm_original_seconds']:.2f} s and {verdict} it "
                f"(time ratio SMC-or-NUTS / RWM = {r['seconds'] / r['rwm_original_seconds']:.2f})"
            )
        else:
            print(f"{n} observations: no SMC/NUTS run reached 0.1 reference sd on every feature")


def plot(rows, checkpoints, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted({r["backend"] for r in rows if "max_mean_error_sd" in r})
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name in names:
        series = [r for r in rows if r["backend"] == name and "max_mean_error_sd" in r]
        axes[0].plot([r["observations"] for r in series], [r["max_mean_error_sd"] for r in series], "-o", label=name)
        axes[1].plot([r["seconds"] for r in series], [r["max_mean_error_sd"] for r in series], "o", label=name)
    for ax in axes:
        ax.axhline(0.1, color="k", ls=":", lw=1)
        ax.set_yscale("log")
        ax.set_ylabel("max over features |mean − ref| / ref sd")
    axes[0].set_xlabel("observations")
    axes[1].set_xlabel("wall seconds (steady state)")
    axes[1].set_xscale("log")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
