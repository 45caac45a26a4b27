"""The names of ard-pp 0.1 that one name per concept replaced (`*Settings` -> `*Config`, `pool` ->
`candidate_set`, the planner's `config` -> `planner`, `settings` -> `config`) still work for one
release: each resolves to the new object, or does what the new keyword does, with a
DeprecationWarning."""

from __future__ import annotations

import importlib
import pickle
import warnings

import jax
import numpy as np
import pytest

from ard_pp import acquire, design
from ard_pp.acquire import AcquisitionConfig
from ard_pp.env.lavaland import LavalandWorld
from ard_pp.infer import BACKENDS, NUTSConfig, RWMConfig, SIRConfig, SMCConfig, default_config, infer
from ard_pp.model import ModelConfig, ObservationData
from ard_pp.plan import plan_product, plan_trajectories

RENAMED = [
    ("ard_pp.infer", "SIRSettings", SIRConfig),
    ("ard_pp.infer", "SMCSettings", SMCConfig),
    ("ard_pp.infer", "NUTSSettings", NUTSConfig),
    ("ard_pp.infer", "RWMSettings", RWMConfig),
    ("ard_pp.infer", "default_settings", default_config),
    ("ard_pp.infer.sir", "SIRSettings", SIRConfig),
    ("ard_pp.infer.smc", "SMCSettings", SMCConfig),
    ("ard_pp.infer.mcmc", "NUTSSettings", NUTSConfig),
    ("ard_pp.infer.mcmc", "RWMSettings", RWMConfig),
    ("ard_pp.acquire", "AcquisitionSettings", AcquisitionConfig),
]


@pytest.mark.parametrize("module, old, new", RENAMED)
def test_an_old_name_is_the_new_object_with_a_deprecation_warning(module, old, new):
    with pytest.warns(DeprecationWarning, match=rf"{module}\.{old} is deprecated.*use {module}\.{new.__name__}"):
        assert getattr(importlib.import_module(module), old) is new


def test_the_old_union_and_the_backends_old_field_resolve_with_a_warning():
    infer_module = importlib.import_module("ard_pp.infer")
    with pytest.warns(DeprecationWarning, match="InferenceConfig"):
        assert infer_module.InferenceSettings is infer_module.InferenceConfig
    with pytest.warns(DeprecationWarning, match="config_type"):
        assert BACKENDS["smc"].settings_type is SMCConfig
    with pytest.raises(AttributeError, match="no attribute 'NoSuchSettings'"):
        infer_module.NoSuchSettings  # noqa: B018 -- only the renamed names resolve


@pytest.mark.parametrize(
    "value, old, new",
    [
        (SMCConfig(num_particles=100), b"SMCSettings", b"SMCConfig"),
        (NUTSConfig(num_chains=2), b"NUTSSettings", b"NUTSConfig"),
        (AcquisitionConfig(num_candidates=8), b"AcquisitionSettings", b"AcquisitionConfig"),
    ],
)
def test_a_pickle_that_names_the_old_class_loads_as_the_new_one(value, old, new):
    """The service's snapshots pickle sessions; one written by ard-pp 0.1 names `SMCSettings`."""
    blob = pickle.dumps(value, protocol=2)  # names classes as text: "module\nname\n"
    assert b"\n" + new + b"\n" in blob
    written_by_0_1 = blob.replace(b"\n" + new + b"\n", b"\n" + old + b"\n")
    with pytest.warns(DeprecationWarning):
        loaded = pickle.loads(written_by_0_1)
    assert type(loaded) is type(value) and loaded == value


def _data() -> ObservationData:
    rng = np.random.default_rng(0)
    return ObservationData(
        proxy_features=jax.numpy.asarray(rng.normal(size=(1, 4)), jax.numpy.float32),
        normaliser_features=jax.numpy.asarray(rng.normal(size=(1, 4, 8)), jax.numpy.float32),
        mask=jax.numpy.ones(1, jax.numpy.float32),
    )


def test_infer_takes_the_old_settings_keyword_with_a_warning():
    data, model, config = _data(), ModelConfig(num_normalisers=8), SIRConfig(num_particles=64)
    features = ("a", "b", "c", "d")
    new = infer("sir", jax.random.key(0), data, model, features, config=config)
    with pytest.warns(DeprecationWarning, match=r"infer\(settings=\.\.\.\) is deprecated.*config="):
        old = infer("sir", jax.random.key(0), data, model, features, settings=config)
    np.testing.assert_array_equal(old.log_reward_weights, new.log_reward_weights)
    with pytest.raises(TypeError, match="both config= and its deprecated name settings="):
        infer("sir", jax.random.key(0), data, model, features, config=config, settings=config)


def test_planning_takes_the_old_config_keyword_for_the_planner_with_a_warning():
    world = LavalandWorld()
    tasks = world.initial_tasks()
    weights = np.ones((len(tasks), len(world.features)), np.float32)
    new = plan_trajectories(weights, tasks, planner=world.default_planner, world=world)
    with pytest.warns(DeprecationWarning, match=r"plan_trajectories\(config=\.\.\.\).*planner="):
        old = plan_trajectories(weights, tasks, config=world.default_planner, world=world)
    np.testing.assert_array_equal(old.features, new.features)
    with pytest.warns(DeprecationWarning, match=r"plan_product\(config=\.\.\.\).*planner="):
        product = plan_product(weights[:1], tasks, config=world.default_planner, world=world)
    np.testing.assert_array_equal(product.features, new.features)


def test_proposals_take_the_old_pool_and_settings_keywords_with_a_warning():
    world = LavalandWorld()
    candidate_set = world.devel_tasks()[:40]
    session = design.start_session(design.DesignConfig(world=world, model=ModelConfig(num_normalisers=8)), seed=3)
    new = design.propose(session, "random", top_k=2, num_candidates=5, candidate_set=candidate_set)
    with pytest.warns(DeprecationWarning, match=r"propose\(pool=\.\.\.\).*candidate_set="):
        old = design.propose(session, "random", top_k=2, num_candidates=5, pool=candidate_set)
    np.testing.assert_array_equal(old.candidate_tasks, new.candidate_tasks)
    assert all(any(np.array_equal(t, c) for c in candidate_set) for t in new.candidate_tasks)

    key, config = jax.random.key(1), AcquisitionConfig(num_candidates=5)
    arguments = (key, "random", None, world, world.default_planner, session.config.model)
    direct = acquire.propose(*arguments, candidate_set=candidate_set, config=config)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        by_old_names = acquire.propose(*arguments, pool=candidate_set, settings=config)
    assert sorted(str(w.message).split("(")[1].split("=")[0] for w in caught) == ["pool", "settings"]
    assert all(w.category is DeprecationWarning for w in caught)
    np.testing.assert_array_equal(by_old_names.candidate_tasks, direct.candidate_tasks)
