"""One kernel API for every backend: `algorithm(model, settings)` gives a pure `(init, step)` pair
with `init(key, data)` and `step(key, state, data) -> (state, info)`; SIR's state carries the mask
of the observations it has seen; move kernels build a named `MoveParts`; `DesignConfig` takes typed
inference settings (the old backend= spelling warns)."""

import dataclasses
import pickle

import jax
import numpy as np
import pytest

from ard_pp import design
from ard_pp.env.lavaland import LavalandWorld
from ard_pp.infer import (
    BACKENDS,
    HMC,
    Algorithm,
    HistogramIMH,
    MoveParts,
    NUTSConfig,
    RandomWalk,
    RWMConfig,
    SIRConfig,
    SMCConfig,
    StudentTIMH,
    algorithm,
    backend_of,
    infer,
    mcmc,
    sir,
    smc,
)
from ard_pp.infer.common import padded
from ard_pp.model import ModelConfig, ObservationData
from tests.test_infer import CONFIG, FEATURES, toy_data

SMALL = {
    "sir": SIRConfig(num_particles=300, rejuvenation_steps=1),
    "smc": SMCConfig(num_particles=200),
    "mcmc": NUTSConfig(num_chains=2, num_warmup=20, num_draws=10, num_init_candidates=8, min_ess=0.0),
    "rwm": RWMConfig(num_chains=2, num_warmup=10, num_draws=50),
}


def first_rows(data: ObservationData, n: int) -> ObservationData:
    return ObservationData(data.proxy_features[:n], data.normaliser_features[:n], data.mask[:n])


@pytest.mark.parametrize("backend", list(SMALL))
def test_every_backend_has_the_same_pair_and_it_vmaps_over_seeds(backend):
    data = padded(toy_data("joint"))
    pair = algorithm(CONFIG, SMALL[backend])
    assert isinstance(pair, Algorithm) and backend_of(SMALL[backend]) == backend
    keys = jax.random.split(jax.random.key(0), (2, 3))
    states = jax.vmap(pair.init, in_axes=(0, None))(keys[0], data)
    states, info = jax.jit(jax.vmap(pair.step, in_axes=(0, 0, None)))(keys[1], states, data)
    leaves = jax.tree_util.tree_leaves((states, info))
    assert leaves and all(leaf.shape[0] == 3 for leaf in leaves)  # one state and info per seed
    assert all(np.isfinite(np.asarray(leaf, np.float64)).all() for leaf in leaves if leaf.dtype != bool)
    # Different seeds, different states.
    first = np.asarray(jax.tree_util.tree_leaves(states)[0])
    assert not np.allclose(first[0], first[1])


# One SIR step's settings for the tests that jit a step by hand (one compiled program for both).
SIR_STEP = SIRConfig(num_particles=300, resample_threshold=0.5, rejuvenation_steps=2)


def test_sir_state_carries_its_data_mask_and_a_step_conditions_only_on_new_rows():
    """Stepping the state by hand through 1, 2, 3 observations gives what infer() gives with
    `previous` (the same keys): the state knows what it has seen, so the caller passes all the data.
    Not bit for bit: infer() rebuilds z from the posterior's θ, which rounds, and a rare MH
    decision of the moves flips, so almost all particles are equal."""
    full = toy_data("joint")
    settings = SIR_STEP  # compiled once here, reused by the next test
    init, step = sir.algorithm(CONFIG, settings)
    step = jax.jit(step)
    previous, state = None, None
    for n in (1, 2, 3):
        data = padded(first_rows(full, n))
        previous = infer("sir", jax.random.key(n), first_rows(full, n), CONFIG, FEATURES, settings, previous)
        key_init, key_update = jax.random.split(jax.random.key(n))
        state = init(key_init, data) if state is None else state  # 1 to 3 rows: one bucket of 4
        state, info = step(key_update, state, data)
        assert int(np.sum(state.data_mask)) == n
        theta = sir.to_posterior(state, CONFIG, FEATURES).log_reward_weights
        assert np.mean(np.all(np.abs(theta - previous.log_reward_weights) < 1e-4, axis=-1)) > 0.98
        increment = float(previous.info["log_evidence_increment"])
        assert float(info.log_evidence_increment) == pytest.approx(increment, abs=1e-3)
    # Nothing new: the weights stay, the evidence does not move.
    _, info = step(jax.random.key(9), state, padded(full))
    assert float(info.log_evidence_increment) == pytest.approx(0.0, abs=1e-6)
    np.testing.assert_allclose(info.log_importance_weights_before_resampling, state.log_importance_weights, atol=1e-6)


def test_sir_block_size_comes_from_its_settings():
    data = padded(toy_data("joint"))
    results = []
    assert SIR_STEP.num_particles == 300 and SIR_STEP.batch_size == 128  # blocks with a remainder
    for batch_size in (0, 128):  # all at once, and blocks with a remainder (300 = 2 · 128 + 44)
        settings = dataclasses.replace(SIR_STEP, batch_size=batch_size)
        init, step = sir.algorithm(CONFIG, settings)
        state, _ = jax.jit(step)(jax.random.key(2), init(jax.random.key(1), data), data)
        results.append(np.asarray(state.z))
    for other in results[1:]:  # blocks change how the work is batched, not what is computed
        assert np.mean(np.all(np.abs(other - results[0]) < 1e-4, axis=-1)) > 0.98
    with pytest.raises(ValueError, match="batch_size"):
        SIRConfig(batch_size=-1)


def test_smc_steps_take_the_data_and_report_per_step():
    data = padded(toy_data("joint"))
    init, step = smc.algorithm(CONFIG, SMCConfig(num_particles=300))
    state, step = init(jax.random.key(0), data), jax.jit(step)
    lambdas = []
    while float(state.tempered.tempering_param) < 1.0:
        state, info = step(jax.random.fold_in(jax.random.key(1), len(lambdas)), state, data)
        lambdas.append(float(info.tempering_param))
        assert info.ancestors.shape == (300,) and 0 <= float(info.acceptance_rate) <= 1
    assert lambdas == sorted(lambdas) and lambdas[-1] == 1.0 and int(state.num_steps) == len(lambdas)


def test_move_kernels_build_named_parts_and_their_class_facts_are_not_settings():
    for kernel in (RandomWalk(), StudentTIMH(), HistogramIMH(), HMC()):
        parts = kernel.build(lambda z: z)
        assert isinstance(parts, MoveParts) and callable(parts.fit_parameters)
        assert "moves_particles" not in {field.name for field in dataclasses.fields(kernel)}
    assert HMC.moves_particles is False and HistogramIMH().moves_particles is True
    with pytest.raises(TypeError):
        HMC(moves_particles=True)  # a fact about HMC, not a setting
    with pytest.raises(TypeError):
        RandomWalk(name="other")


def test_design_config_takes_typed_inference_settings_and_the_old_spelling_warns():
    world = LavalandWorld()
    model = ModelConfig(num_normalisers=10)
    config = design.DesignConfig(world=world, model=model, inference=SMCConfig(num_particles=100))
    assert backend_of(config.inference) == "smc"
    assert design.DesignConfig(world=world).inference == SIRConfig()  # the paper's SIR by default
    with pytest.warns(DeprecationWarning, match="inference="):
        old = design.DesignConfig(
            world=world, model=model, backend="smc", backend_settings=SMCConfig(num_particles=100)
        )
    assert old == config
    with pytest.warns(DeprecationWarning, match="inference"):
        assert old.backend == "smc" and old.backend_settings == SMCConfig(num_particles=100)
    with pytest.warns(DeprecationWarning), pytest.raises(ValueError, match="takes SIRConfig"):
        design.DesignConfig(world=world, backend="sir", backend_settings=SMCConfig())
    with pytest.raises(ValueError, match="inference settings must be one of") as error:
        design.DesignConfig(world=world, inference="sir")
    assert error.value.field == "inference"
    assert dataclasses.replace(config, model=ModelConfig(num_normalisers=20)).inference == config.inference


def test_a_config_pickled_by_the_previous_release_loads():
    """Snapshots of the service pickle the session; one written before `inference` existed loads
    with its backend settings as the inference settings."""
    config = design.DesignConfig(world=LavalandWorld(), inference=SMCConfig(num_particles=100))
    state = dict(config.__dict__)
    state["backend_settings"] = state.pop("inference")
    state["backend"] = "smc"
    old = object.__new__(design.DesignConfig)
    old.__dict__.update(state)  # the attributes ard-pp 0.1 gave it
    loaded = pickle.loads(pickle.dumps(old))
    assert loaded.inference == SMCConfig(num_particles=100) and "backend" not in loaded.__dict__


def test_every_backend_name_maps_to_its_settings_type():
    assert {name: backend.config_type for name, backend in BACKENDS.items()} == {
        "sir": SIRConfig,
        "smc": SMCConfig,
        "mcmc": NUTSConfig,
        "rwm": RWMConfig,
    }
    assert isinstance(mcmc.nuts_algorithm(CONFIG, SMALL["mcmc"]), Algorithm)
