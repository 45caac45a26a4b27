"""The designer's rationality over the wire (docs/service.md, docs/model.md): a session whose
SessionConfig sets a BetaPrior integrates β out, echoes the prior with its defaults filled in,
reports where the posterior over β went, and refuses bad priors naming the field. A small Lavaland
session on the shared server."""

import grpc
import numpy as np
import pytest

from ard_pp.design import rationality_posterior
from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.client import field_violations
from ard_pp_service.launcher import SMALL_SESSION

LAVALAND = {**SMALL_SESSION, "world": "lavaland", "mode": "joint"}
PROXY = {"target": 1.0, "dirt": 0.1, "grass": 0.4, "lava": 0.01}


def test_a_session_integrates_beta_out_and_reports_its_posterior(client):
    session = client.create_session(**LAVALAND, beta_prior=pb.BetaPrior(num_points=5, decades_above=2.0))
    echoed = session.config.beta_prior
    assert (echoed.decades, echoed.num_points, echoed.log10_sd, echoed.decades_above) == (2.0, 5, 1.0, 2.0)
    assert echoed.shape == pb.BETA_PRIOR_SHAPE_LOG_UNIFORM
    assert client.get_session(session.session_id).config.beta_prior == echoed  # stored and read back
    client.update_belief(session.session_id, PROXY, ["env-0"])
    posterior = client.stub.GetPosterior(pb.GetPosteriorRequest(session_id=session.session_id))
    assert np.allclose(posterior.beta_grid, 0.1 * 10.0 ** np.linspace(-2, 2, 5))
    assert len(posterior.beta_posterior) == 5 and min(posterior.beta_posterior) >= 0
    assert sum(posterior.beta_posterior) == pytest.approx(1.0, abs=1e-5)


def test_a_default_prior_stops_at_the_assumed_beta(client):
    session = client.create_session(**LAVALAND, beta_prior=pb.BetaPrior(num_points=3))
    echoed = session.config.beta_prior
    assert echoed.HasField("decades_above") and echoed.decades_above == 0.0
    client.update_belief(session.session_id, PROXY, ["env-0"])
    posterior = client.stub.GetPosterior(pb.GetPosteriorRequest(session_id=session.session_id))
    assert np.allclose(posterior.beta_grid, [0.001, 0.01, 0.1])


def test_a_stored_prior_from_before_decades_above_keeps_its_symmetric_grid():
    """Sessions stored when every grid was symmetric read back with that grid (SessionSpec.stored);
    a spec stored now reads back as it was."""
    from ard_pp_service.schemas import BetaPriorSpec, SessionSpec

    prior = {"decades": 1.0, "num_points": 5, "shape": "log-uniform", "log10_sd": 1.0}
    old = {"world": "lavaland", "beta_prior": prior}
    assert SessionSpec.stored(old).beta_prior == BetaPriorSpec(decades=1.0, num_points=5, decades_above=1.0)
    now = SessionSpec(world="lavaland", beta_prior=BetaPriorSpec(num_points=5))
    assert SessionSpec.stored(now.model_dump(mode="json")) == now
    assert SessionSpec.stored(now.model_dump(mode="json")).beta_prior.library().exponents().max() == 0.0


def test_a_fixed_beta_session_has_no_beta_posterior(client):
    session = client.create_session(**LAVALAND)
    assert not session.config.HasField("beta_prior")
    client.update_belief(session.session_id, PROXY, ["env-0"])
    posterior = client.stub.GetPosterior(pb.GetPosteriorRequest(session_id=session.session_id))
    assert list(posterior.beta_grid) == [] and list(posterior.beta_posterior) == []


@pytest.mark.parametrize(
    "prior, field",
    [
        (pb.BetaPrior(decades=0.0), "config.beta_prior.decades"),
        (pb.BetaPrior(decades=float("nan")), "config.beta_prior.decades"),
        (pb.BetaPrior(num_points=1), "config.beta_prior.num_points"),
        (pb.BetaPrior(num_points=102), "config.beta_prior.num_points"),
        (pb.BetaPrior(log10_sd=-1.0), "config.beta_prior.log10_sd"),
        (pb.BetaPrior(shape=99), "config.beta_prior.shape"),
        (pb.BetaPrior(decades_above=-1.0), "config.beta_prior.decades_above"),
        (pb.BetaPrior(decades_above=11.0), "config.beta_prior.decades_above"),
    ],
)
def test_bad_priors_are_refused_naming_the_field(client, prior, field):
    with pytest.raises(grpc.RpcError) as caught:
        client.create_session(**LAVALAND, beta_prior=prior)
    assert caught.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert [path for path, _ in field_violations(caught.value)] == [field]


def test_the_library_refuses_a_beta_posterior_of_a_fixed_beta_session():
    from ard_pp import design
    from ard_pp.env.lavaland import LavalandWorld
    from ard_pp.errors import InvalidInputError

    session = design.start_session(design.DesignConfig(world=LavalandWorld()))
    with pytest.raises(InvalidInputError) as caught:
        rationality_posterior(session)
    assert caught.value.field == "beta_prior"
