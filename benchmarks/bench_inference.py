"""SIR vs SMC vs MCMC on any world, against a long reference posterior (the highway by default).

A simulated designer (docs/model.md) gives proxies on the world's initial environments (the highway's
T1, T2; `--world lavaland` for Lavaland's two lava-free maps) and then fixed random ones from the candidate set.
After 2, 5 and 10 observations every backend is run `--repeats` times (different seeds) and
compared with a reference posterior: error of the posterior mean and sd per feature in units of
the reference sd (the worst over the repeats), the energy distance between the two (standardised
by the reference sd), wall time (median; compile time separate) and ESS per second. The
belief-update time of a new observation (normaliser planning included) is measured for SIR and SMC.

The reference is importance sampling from the prior with 2^22 draws (2^21 with --quick; weight
ESS 10^4-6·10^4 here, Pareto k̂ reported), cross-checked against a long multi-chain NUTS run
whose R-hat and distance to the importance sample are reported. (An 8-chain, 1500-draw NUTS run
alone was measured 0.08 sd off after 10 observations – as far off as the accuracy asked of the
backends – while a 16-chain, 4000-draw one agreed with the importance sample to 0.03 sd.)

    python -m benchmarks.bench_inference --quick          # a few minutes
    python -m benchmarks.bench_inference --json --out benchmarks/results/bench_inference.json
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

from ard_pp import diagnostics
from ard_pp.env import true_weight_vector
from ard_pp.evidence import environment_set, new_evidence, observe, plan_normalisers, simulated_proxy
from ard_pp.infer import HMC, NUTSConfig, RandomWalk, RWMConfig, SIRConfig, SMCConfig, StudentTIMH, infer
from ard_pp.model import ModelConfig

from .common import add_planner_arguments, emit, executor_from_args, planner_from_args, provenance, world_from_args

SEED = 2021


def backends(quick: bool) -> dict[str, tuple[str, object]]:
    scale = 1 if not quick else 0.5
    return {
        "sir": ("sir", SIRConfig(num_particles=int(8000 * scale))),
        "sir+rejuvenation": ("sir", SIRConfig(num_particles=int(4000 * scale), rejuvenation_steps=5)),
        "sir+rmh-rejuvenation": (
            "sir",
            SIRConfig(num_particles=int(4000 * scale), rejuvenation_steps=20, rejuvenation=RandomWalk()),
        ),
        # SIR as the design loop uses it: one update per observation, each from the last posterior.
        "sir sequential": ("sir-sequential", SIRConfig(num_particles=int(8000 * scale))),
        "sir+rejuvenation sequential": (
            "sir-sequential",
            SIRConfig(num_particles=int(4000 * scale), rejuvenation_steps=5),
        ),
        "smc (default)": ("smc", SMCConfig()),
        "smc-rmh": ("smc", SMCConfig(kernel=RandomWalk(), num_particles=int(4000 * scale), num_mcmc_steps=10)),
        "smc-imh": ("smc", SMCConfig(kernel=StudentTIMH(), num_particles=int(4000 * scale), num_mcmc_steps=5)),
        "smc-hmc": ("smc", SMCConfig(kernel=HMC(), num_particles=int(2000 * scale), num_mcmc_steps=5)),
        "nuts": ("mcmc", NUTSConfig(num_chains=4, num_warmup=400, num_draws=int(1000 * scale))),
        "rwm-original": ("rwm", RWMConfig()),
    }


def reference_settings(quick: bool) -> tuple[SIRConfig, NUTSConfig]:
    """(importance sampling from the prior, the NUTS cross-check)."""
    importance = SIRConfig(num_particles=2**21 if quick else 2**22, resample_threshold=0.0)
    return importance, NUTSConfig(num_chains=8, num_warmup=600, num_draws=1500 if quick else 4000)


def equal_weight_draws(posterior, num: int, seed: int) -> np.ndarray:
    return posterior.resample(jax.random.key(seed), num)


def energy_distance(x: np.ndarray, y: np.ndarray) -> float:
    """Energy distance between two samples (n, F) and (m, F)."""

    def mean_distance(a, b):
        return float(np.mean(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)))

    return 2 * mean_distance(x, y) - mean_distance(x, x) - mean_distance(y, y)


def timed_infer(backend, settings, data, model, features, key, previous=None, repeats: int = 1):
    """(posteriors, compile seconds, steady seconds of each repeat): a first call compiles, then
    `repeats` calls with keys folded from `key`. Backend "sir-sequential" conditions SIR on the
    observations one at a time (`repeats` full sequences, timed in all)."""
    run = lambda key: infer(backend, key, data, model, features, settings, previous)  # noqa: E731
    if backend == "sir-sequential":
        run = lambda key: sequential_sir(key, data, model, features, settings)  # noqa: E731
    started = time.perf_counter()
    run(key)
    first = time.perf_counter() - started
    posteriors, seconds = [], []
    for repeat in range(repeats):
        started = time.perf_counter()
        posteriors.append(run(jax.random.fold_in(key, repeat)))
        seconds.append(time.perf_counter() - started)
    return posteriors, max(first - min(seconds), 0.0), seconds


def sequential_sir(key, data, model, features, settings):
    """SIR updated with observations 1, 2, ..., N in turn, each update from the last posterior."""
    posterior = None
    for n in range(1, data.proxy_features.shape[0] + 1):
        seen = type(data)(*(field[:n] for field in data))
        posterior = infer("sir", jax.random.fold_in(key, n), seen, model, features, settings, posterior)
    return posterior


def score(name, n, posteriors, seconds, compile_s, ref_mean, ref_sd, ref_draws) -> dict:
    """A result row: the worst errors over the repeats, the median time, the mean ESS."""
    mean_errors = np.array([np.abs(p.mean() - ref_mean) / ref_sd for p in posteriors])  # (repeats, F)
    sd_errors = np.array([np.abs(p.sd() - ref_sd) / ref_sd for p in posteriors])
    ess = float(np.mean([effective_size(p) for p in posteriors]))
    worst = int(np.argmax(mean_errors.max(axis=1)))
    draws = equal_weight_draws(posteriors[worst], 1500, 1)
    steady = float(np.median(seconds))
    return {
        "observations": n,
        "backend": name,
        "repeats": len(posteriors),
        "mean_error_sd": mean_errors[worst].tolist(),
        "max_mean_error_sd": float(mean_errors.max()),
        "max_mean_error_sd_each_repeat": mean_errors.max(axis=1).tolist(),
        "sd_error_rel": sd_errors[worst].tolist(),
        "max_sd_error_rel": float(sd_errors.max()),
        "energy_distance": energy_distance(draws / ref_sd, ref_draws / ref_sd),
        "compile_s": compile_s,
        "seconds": steady,
        "seconds_each_repeat": list(seconds),
        "ess": ess,
        "ess_per_s": ess / steady,
        "reaches_reference_accuracy": bool(mean_errors.max() <= 0.1),
        "info": {k: float(np.mean(v)) for k, v in posteriors[0].info.items() if np.size(v) and np.ndim(v) <= 1},
        "warnings": diagnostics.warnings(posteriors[worst]),
    }


def effective_size(posterior) -> float:
    if diagnostics.is_particle_set(posterior):
        return diagnostics.particle_ess(posterior)
    return float(np.min(diagnostics.ess_bulk(posterior)))


def gather_evidence(world, model, planner, num_observations: int, progress: bool, executor=None):
    """Evidence snapshots after each simulated observation (independent mode: newest env only)."""
    devel = world.devel_tasks()
    rng = np.random.default_rng(SEED)
    tasks = np.concatenate([world.initial_tasks(), devel[rng.choice(len(devel), num_observations, replace=False)]])
    evidence = new_evidence(jax.random.key(SEED), world, model, planner)
    snapshots = []
    for i in range(num_observations):
        environments = environment_set(evidence, tasks[i : i + 1])
        evidence = plan_normalisers(evidence, environments, executor=executor)
        proxy = simulated_proxy(jax.random.key(SEED + i), evidence, environments, true_weight_vector(world))
        evidence = observe(evidence, proxy, environments, executor=executor)
        snapshots.append(evidence)
        if progress:
            print(f"  observation {i + 1}/{num_observations} gathered", file=sys.stderr, flush=True)
    return snapshots, tasks


def update_time(snapshots, tasks, backend: str, settings, model, features, executor=None) -> dict:
    """Seconds to take in the next observation: plan its environment for the normalisers and the
    proxy, then update the belief (SIR from the previous posterior, SMC from scratch)."""
    base = snapshots[1]
    previous = infer(backend, jax.random.key(0), base.data(), model, features, settings)
    # Warm the compiled planner and sampler at the bucket sizes the update uses.
    infer(backend, jax.random.key(1), snapshots[2].data(), model, features, settings, previous)
    started = time.perf_counter()
    environments = environment_set(base, tasks[5:6])
    evidence = plan_normalisers(base, environments, executor=executor)
    proxy = simulated_proxy(jax.random.key(99), evidence, environments, true_weight_vector(base.world))
    evidence = observe(evidence, proxy, environments, executor=executor)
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
    parser.add_argument("--repeats", type=int, default=0, help="runs per backend and checkpoint (default 3, quick 2)")
    add_planner_arguments(parser)
    args = parser.parse_args()
    world = world_from_args(args)
    planner = planner_from_args(args, world)
    executor = executor_from_args(args)
    checkpoints = [int(c) for c in args.checkpoints.split(",")]

    model = ModelConfig(num_normalisers=args.normalisers)
    features = world.features
    log = lambda message: print(message, file=sys.stderr, flush=True)  # noqa: E731

    # The update-time measurement needs at least 4 observations (see update_time).
    num_gathered = max(checkpoints + [4])
    log(f"gathering {num_gathered} simulated observations (K = {args.normalisers}) ...")
    started = time.perf_counter()
    snapshots, tasks = gather_evidence(world, model, planner, num_gathered, progress=True, executor=executor)
    gathering_s = time.perf_counter() - started

    repeats = args.repeats or (2 if args.quick else 3)
    importance_settings, nuts_settings = reference_settings(args.quick)
    rows = []
    for n in checkpoints:
        data = snapshots[n - 1].data()
        log(f"[{n} observations] reference: importance sampling, {importance_settings.num_particles} prior draws ...")
        started = time.perf_counter()
        reference = infer("sir", jax.random.key(7), data, model, features, importance_settings)
        reference_s = time.perf_counter() - started
        ref_mean, ref_sd = reference.mean(), reference.sd()
        ref_draws = equal_weight_draws(reference, 1500, 0)
        log(f"[{n} observations] NUTS cross-check ...")
        (nuts_reference,), _, (nuts_s,) = timed_infer("mcmc", nuts_settings, data, model, features, jax.random.key(8))
        for name, (backend, settings) in backends(args.quick).items():
            log(f"[{n} observations] {name} ...")
            try:
                posteriors, compile_s, seconds = timed_infer(
                    backend, settings, data, model, features, jax.random.key(n), repeats=repeats
                )
            except Exception as error:  # report honestly, keep going
                rows.append({"observations": n, "backend": name, "error": repr(error)})
                continue
            rows.append(score(name, n, posteriors, seconds, compile_s, ref_mean, ref_sd, ref_draws))
        nuts_error = np.abs(nuts_reference.mean() - ref_mean) / ref_sd
        rows.append(
            {
                "observations": n,
                "backend": "reference",
                "method": f"importance sampling from the prior, {importance_settings.num_particles} draws",
                "seconds": reference_s,
                "weight_ess": diagnostics.particle_ess(reference),
                "pareto_khat": diagnostics.pareto_khat(reference),
                "reference_sd": ref_sd.tolist(),
                "reference_mean": ref_mean.tolist(),
                "nuts_cross_check": {
                    "chains": nuts_settings.num_chains,
                    "draws_per_chain": nuts_reference.num_draws,  # blocks added until the ESS target
                    "seconds": nuts_s,
                    "max_rhat": float(np.nanmax(diagnostics.rhat(nuts_reference))),
                    "max_mean_difference_sd": float(nuts_error.max()),
                    "max_sd_difference_rel": float(np.max(np.abs(nuts_reference.sd() - ref_sd) / ref_sd)),
                },
            }
        )

    log("belief-update time of a new observation ...")
    updates = {
        name: update_time(snapshots, tasks, backend, settings, model, features, executor)
        for name, (backend, settings) in backends(args.quick).items()
        if backend in ("sir", "smc")  # the sequential rows are SIR updates too
    }

    # The headline comparison: fastest accurate SMC/NUTS run vs the original's random-walk MH.
    ratios = {}
    for n in checkpoints:
        at_n = [r for r in rows if r["observations"] == n and "error" not in r and r["backend"] != "reference"]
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
        "repeats": repeats,
        "rows": rows,
        "update_seconds": updates,
        "accurate_vs_rwm": ratios,
        **provenance(),
    }
    if args.plot:
        plot(rows, checkpoints, args.plot)
    emit(report, args.out, args.json, lambda: print_table(rows, updates, ratios))
    return 0


def print_table(rows, updates, ratios) -> None:
    print(
        f"{'obs':>3} {'backend':<28} {'max |Δmean|/sd':>15} {'max |Δsd|/sd':>13} {'energy':>8} "
        f"{'seconds':>8} {'compile':>8} {'ESS/s':>9}"
    )
    for r in rows:
        if "error" in r:
            print(f"{r['observations']:>3} {r['backend']:<28} FAILED: {r['error'][:60]}")
        elif r["backend"] == "reference":
            nuts = r["nuts_cross_check"]
            print(
                f"{r['observations']:>3} {'reference (IS)':<28} weight ESS {r['weight_ess']:.0f}, Pareto k "
                f"{r['pareto_khat']:.2f}, {r['seconds']:.1f} s; NUTS {nuts['chains']}x{nuts['draws_per_chain']}: "
                f"R-hat {nuts['max_rhat']:.3f}, max |Δmean|/sd {nuts['max_mean_difference_sd']:.3f}, "
                f"{nuts['seconds']:.1f} s"
            )
        else:
            print(
                f"{r['observations']:>3} {r['backend']:<28} {r['max_mean_error_sd']:>15.3f} "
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
                f"{n} observations: fastest SMC/NUTS within 0.1 reference sd (every repeat): {r['fastest_accurate']} "
                f"in {r['seconds']:.2f} s; the original RWM took {r['rwm_original_seconds']:.2f} s and {verdict} it "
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
