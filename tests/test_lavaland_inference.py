"""Every backend on Lavaland's own evidence against a brute-force reference posterior (importance
sampling from the prior), in both modes and after adding `near_lava`."""

import jax
import numpy as np
import pytest

from ard_pp import design, diagnostics
from ard_pp.env.lavaland import LavalandWorld
from ard_pp.infer import NUTSConfig, RWMConfig, SIRConfig, SMCConfig, infer
from ard_pp.model import ModelConfig, log_likelihood

MODEL_SIZE = 200
BACKENDS = {
    "sir": SIRConfig(num_particles=4000, rejuvenation_steps=10),
    "smc": SMCConfig(num_particles=3000),
    "mcmc": NUTSConfig(num_chains=4, num_warmup=400, num_draws=1000),
    "rwm": RWMConfig(num_chains=2, num_draws=20_000),
}
# The default run checks every backend on the joint, augmented case and independent mode's evidence
# with random-walk Metropolis (its program compiles in about 2 s, SMC's in 11: the time here is
# compilation, as the model's mode is a static setting, each mode's programs are their own);
# `make test-slow` runs the whole matrix (the toy brute-force tests in test_infer.py cover both
# modes for every backend in the default run, SMC on Lavaland is the joint case's).
CASES = ["independent", "joint", "joint+near_lava"]
DEFAULT_RUN = {("joint+near_lava", b) for b in ("sir", "smc", "mcmc", "rwm")} | {("independent", "rwm")}


@pytest.fixture(scope="module")
def world():
    return LavalandWorld()


def reference_moments(data, model, num_features, num_draws=2**19):
    """Posterior mean and sd of log w by importance sampling from the box prior (and its ESS)."""
    key = jax.random.key(99)
    theta = jax.random.uniform(key, (num_draws, num_features), minval=model.prior_low, maxval=model.prior_high)
    log_w = jax.lax.map(lambda t: log_likelihood(t, data, model.beta), theta, batch_size=8192)
    log_w = np.asarray(log_w, np.float64)
    p = np.exp(log_w - log_w.max())
    p /= p.sum()
    theta = np.asarray(theta, np.float64)
    mean = p @ theta
    return mean, np.sqrt(p @ (theta - mean) ** 2), 1.0 / np.sum(p**2)


@pytest.fixture(scope="module")
def cases(world):
    """Builds each case once: (evidence data, model, features, reference moments) after the two
    lava-free maps and the two hardest lava maps."""
    built = {}

    def build(name):
        if name not in built:
            mode = name.split("+")[0]
            config = design.DesignConfig(world=world, model=ModelConfig(num_normalisers=MODEL_SIZE, mode=mode))
            session = design.start_session(config, seed=4)
            hardest = np.argsort(-world.difficulty(world.devel_tasks()), kind="stable")[:2]
            for task in list(world.initial_tasks()) + list(world.devel_tasks()[hardest]):
                session = design.simulated_update(session, task[None])
            if "+" in name:
                session = design.add_feature(session, "near_lava", reinfer=False)
            data, features = session.evidence.data(), session.evidence.world.features
            built[name] = data, config.model, features, reference_moments(data, config.model, len(features))
        return built[name]

    return build


def matrix():
    for name in CASES:
        for backend in BACKENDS:
            marks = () if (name, backend) in DEFAULT_RUN else (pytest.mark.slow,)
            yield pytest.param(name, backend, marks=marks, id=f"{name}-{backend}")


@pytest.mark.parametrize("name, backend", list(matrix()))
def test_backend_matches_the_brute_force_posterior_on_lavaland(cases, name, backend):
    data, model, features, (mean, sd, reference_ess) = cases(name)
    assert reference_ess > 5000, reference_ess
    posterior = infer(backend, jax.random.key(3), data, model, features, BACKENDS[backend])
    if diagnostics.is_particle_set(posterior):
        ess = diagnostics.particle_ess(posterior)
    else:
        ess = float(np.min(diagnostics.ess_bulk(posterior)))
    assert ess > 100, ess
    # The highway's tolerance: Monte Carlo error of the backend (4 sd/sqrt(ESS)) and of the
    # reference, and never looser than 0.1 reference sd beyond those.
    tolerance = 4 * sd / np.sqrt(ess) + 4 * sd / np.sqrt(reference_ess) + 0.1 * sd
    np.testing.assert_array_less(np.abs(posterior.mean() - mean), tolerance)
    np.testing.assert_array_less(np.abs(posterior.sd() - sd), 3 * tolerance)
    assert posterior.features == features
