"""A Lavaland session through the real server and the Python client: every RPC, every acquisition,
feature augmentation, and the world's own refusals (bad maps, planners it does not have)."""

import grpc
import numpy as np
import pytest

from ard_pp.env.lavaland import LAVA, TARGET, LavalandWorld

from .server_helpers import SMALL

TRUE = {"target": 1.0, "dirt": 0.1, "grass": 0.4, "lava": 4.0}
LAVA_BLIND = {**TRUE, "lava": 0.01}


def status_of(call):
    with pytest.raises(grpc.RpcError) as error:
        call()
    return error.value.code(), error.value.details()


@pytest.fixture(scope="module")
def session(server):
    from ard_pp_service.client import ArdClient

    with ArdClient(server.address) as client:
        created = client.create_session(**{**SMALL, "world": "lavaland", "mode": "joint"})
        yield client, created


def test_a_lavaland_design_loop(session):
    client, created = session
    assert created.config.world == "lavaland" and list(created.features) == list(TRUE)
    # No initial environments given: the world's two lava-free maps are registered.
    assert [e.environment_id for e in created.environments] == ["env-0", "env-1"]
    assert all(LAVA not in e.environment.task[:100] for e in created.environments)
    sid = created.session_id
    first = client.update_belief(sid, LAVA_BLIND, ["env-0"])
    second = client.update_belief(sid, LAVA_BLIND, ["env-1"])
    assert (first.version, second.version) == (1, 2)
    # The proxies never met lava: the posterior stays wide on it.
    sd = {f.feature: f.sd for f in second.summary.features}
    assert sd["lava"] > sd["target"]

    for acquisition in ("max_info", "random", "difficult", "violations"):
        result = client.propose_environment(sid, acquisition=acquisition, top_k=2)
        assert len(result.proposals) == 2, acquisition
        LavalandWorld().check_tasks(np.array([list(p.environment.task) for p in result.proposals]))
    best = client.propose_environment(sid, top_k=1).proposals[0]
    third = client.update_belief(sid, TRUE, [best.environment_id])
    assert third.version == 3 and len(third.environments) == 3

    evaluation = client.evaluate(sid, {"w*": TRUE, "blind": LAVA_BLIND}, num_posterior_samples=4, num_deploy_tasks=20)
    assert evaluation.num_tasks == 20
    regret = {e.label: e.mean_regret for e in evaluation.evaluations}
    assert regret["w*"] == 0.0  # exact planning: w* has no regret at all
    assert set(evaluation.evaluations[0].violations) == {"lava", "missed_target"}

    png = client.render(best.environment_id, {"w*": TRUE, "blind": LAVA_BLIND}, session_id=sid)
    assert png[:4] == b"\x89PNG"
    posterior = client.get_posterior(sid, include_netcdf=True)
    assert len(posterior.log_weights) == posterior.num_chains * posterior.num_draws * 4
    assert posterior.netcdf[:4] == b"\x89HDF"

    grown = client.update_belief(sid, {**TRUE, "near_lava": 0.5}, [best.environment_id], add_feature="near_lava")
    assert [f.feature for f in grown.summary.features] == [*TRUE, "near_lava"]
    assert client.get_session(sid).version == 4


def test_bad_lavaland_requests_are_invalid_argument(session):
    client, _ = session
    created = client.create_session(**{**SMALL, "world": "lavaland"})
    map_ = list(created.environments[0].environment.task)
    two_targets = list(map_)
    two_targets[map_[:100].index(0.0)] = float(TARGET)
    code, message = status_of(lambda: client.update_belief(created.session_id, TRUE, [two_targets]))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "exactly one target" in message
    code, message = status_of(lambda: client.update_belief(created.session_id, TRUE, [map_[:6]]))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "102" in message
    wrong_features = {"target": 1.0, "speed": 1.0}
    code, message = status_of(lambda: client.update_belief(created.session_id, wrong_features, ["env-0"]))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "unknown feature" in message
    code, message = status_of(lambda: client.create_session(world="lavaland", features=["target", "dist_cars"]))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "on world 'lavaland'" in message
    code, message = status_of(lambda: client.create_session(world="mars"))
    assert code == grpc.StatusCode.INVALID_ARGUMENT and "installed worlds" in message and "lavaland" in message
