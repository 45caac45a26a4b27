"""Every validation error over a real connection: INVALID_ARGUMENT, a google.rpc.BadRequest naming
the offending request field by its path (in the proto's own field names), the reason in the
message ahead of any echoed value, and no echoed value longer than the cap. Small Lavaland sessions
on the shared server: nothing here plans."""

import logging
import math
import re
import time

import grpc
import pytest

from ard_pp.errors import InvalidInputError
from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.client import ArdClient, field_violations
from ard_pp_service.errors import MAX_ECHO, MAX_MESSAGE
from ard_pp_service.handlers import status_of as server_status_of
from ard_pp_service.launcher import SMALL_SESSION

HUGE = "q" * 100_000  # 100 KiB: any run of q longer than MAX_ECHO in a reply was echoed uncut
TRUE = {"target": 1.0, "dirt": 0.1, "grass": 0.4, "lava": 4.0}
LAVALAND = {**SMALL_SESSION, "world": "lavaland"}
SAFETY_NET = "unvalidated ValueError"


def environment(task):
    return pb.Environment(task=task)


def by_value(task):
    return pb.EnvironmentRef(environment=environment(task))


class Context:
    """The shared server's client, one Lavaland session and variants of its first map."""

    def __init__(self, client: ArdClient, session: pb.Session) -> None:
        self.client, self.stub, self.sid = client, client.stub, session.session_id
        self.map = list(session.environments[0].environment.task)
        self.bad_code = [7.0, *self.map[1:]]  # a terrain code Lavaland does not have
        self.short = self.map[:6]
        self.nan = [math.nan, *self.map[1:]]

    def create(self, **config):
        environments = [environment(t) for t in config.pop("initial_environments", [])]
        request = pb.CreateSessionRequest(config=pb.SessionConfig(initial_environments=environments, **config))
        return self.stub.CreateSession(request)

    def update(self, proxy=None, environments=None, **fields):
        refs = [pb.EnvironmentRef(environment_id="env-0")] if environments is None else environments
        proxy = TRUE if proxy is None else proxy
        return self.stub.UpdateBelief(
            pb.UpdateBeliefRequest(session_id=self.sid, proxy=proxy, environments=refs, **fields)
        )

    def propose(self, **fields):
        return list(self.stub.ProposeEnvironment(pb.ProposeEnvironmentRequest(session_id=self.sid, **fields)))

    def evaluate(self, weights=(), **fields):
        request = pb.EvaluateRequest(session_id=self.sid, weights=list(weights), **fields)
        return self.stub.Evaluate(request)

    def render(self, weights=(), session=True, **fields):
        fields.setdefault("environment", pb.EnvironmentRef(environment_id="env-0"))
        request = pb.RenderRequest(session_id=self.sid if session else "", weights=list(weights), **fields)
        return self.stub.Render(request)


def weights(values, label="w"):
    return pb.Weights(weights=values, label=label)


# (name, call, the BadRequest field path, a phrase of the reason)
CASES = [
    # CreateSession: everything inside `config`.
    ("backend 99", lambda c: c.create(backend=99), "config.backend", "unknown backend enum value 99"),
    ("backend -7", lambda c: c.create(backend=-7), "config.backend", "unknown backend enum value -7"),
    ("mode 99", lambda c: c.create(mode=99), "config.mode", "unknown mode enum value 99"),
    ("unknown world", lambda c: c.create(world="mars"), "config.world", "installed worlds"),
    ("100 KiB world", lambda c: c.create(world=HUGE), "config.world", "at most 256 characters"),
    ("malformed remote world", lambda c: c.create(world="grpc://no-port"), "config.world", "grpc://HOST:PORT"),
    (
        "unknown feature",
        lambda c: c.create(world="lavaland", features=["target", "speed"]),
        "config.features[1]",
        "unknown feature 'speed' on world 'lavaland'",
    ),
    (
        "100 KiB feature",
        lambda c: c.create(world="lavaland", features=[HUGE]),
        "config.features[0]",
        "at most 64 characters",
    ),
    (
        "repeated feature",
        lambda c: c.create(world="lavaland", features=["target", "lava", "target"]),
        "config.features[2]",
        "distinct",
    ),
    (
        "unknown planner",
        lambda c: c.create(planner="fastest"),
        "config.planner",
        "unknown planner 'fastest' on world 'highway'; its presets: [",
    ),
    (
        "another world's planner",
        lambda c: c.create(world="lavaland", planner="quick"),
        "config.planner",
        "unknown planner 'quick' on world 'lavaland'; its presets: ['exact']",
    ),
    ("100 KiB planner", lambda c: c.create(planner=HUGE), "config.planner", "at most 64 characters"),
    ("prior low >= high", lambda c: c.create(prior_low=2.0, prior_high=1.0), "config.prior_low", "low < high"),
    ("prior high inf", lambda c: c.create(prior_high=math.inf), "config.prior_high", "must be finite"),
    ("beta 0", lambda c: c.create(beta=0.0), "config.beta", "beta must be positive"),
    ("too many particles", lambda c: c.create(num_particles=10**6), "config.num_particles", "less than or equal"),
    ("negative normalisers", lambda c: c.create(num_normalisers=-1), "config.num_normalisers", "greater than"),
    ("too many candidates", lambda c: c.create(num_candidates=5000), "config.num_candidates", "less than or equal"),
    (
        "negative rejuvenation",
        lambda c: c.create(rejuvenation_steps=-1),
        "config.rejuvenation_steps",
        "greater than",
    ),
    (
        "initial environment of the wrong length",
        lambda c: c.create(world="lavaland", initial_environments=[c.map, c.short]),
        "config.initial_environments[1].task",
        "102 finite numbers",
    ),
    (
        "initial environment with an invalid cell",
        lambda c: c.create(world="lavaland", initial_environments=[c.map, c.map, c.bad_code]),
        "config.initial_environments[2].task",
        "terrain codes must be integers",
    ),
    (
        "initial environment not finite",
        lambda c: c.create(world="lavaland", initial_environments=[c.nan]),
        "config.initial_environments[0].task",
        "non-finite numbers",
    ),
    # Sessions by id, pages.
    ("100 KiB session id", lambda c: c.client.get_session(HUGE), "session_id", "1 to 128 characters"),
    ("page size -1", lambda c: c.stub.ListSessions(pb.ListSessionsRequest(page_size=-1)), "page_size", "[0, 500]"),
    (
        "bogus page token",
        lambda c: c.stub.ListSessions(pb.ListSessionsRequest(page_token="x")),
        "page_token",
        "not one",
    ),
    (
        "100 KiB page token",
        lambda c: c.stub.ListSessions(pb.ListSessionsRequest(page_token=HUGE)),
        "page_token",
        "at most 128 characters",
    ),
    # UpdateBelief: the proxy.
    ("empty proxy", lambda c: c.update(proxy={}), "proxy", "proxy is empty"),
    (
        "proxy missing a feature",
        lambda c: c.update(proxy={k: v for k, v in TRUE.items() if k != "lava"}),
        'proxy["lava"]',
        "missing weight",
    ),
    ("proxy unknown feature", lambda c: c.update(proxy={**TRUE, "speed": 1.0}), 'proxy["speed"]', "unknown feature"),
    (
        "proxy inactive feature",
        lambda c: c.update(proxy={**TRUE, "near_lava": 1.0}),
        'proxy["near_lava"]',
        "not active in this session",
    ),
    (
        "proxy 100 KiB feature",
        lambda c: c.update(proxy={**TRUE, HUGE: 1.0}),
        'proxy["' + "q" * MAX_ECHO + '..."]',
        "at most 64 characters",
    ),
    ("proxy weight 0", lambda c: c.update(proxy={**TRUE, "dirt": 0.0}), 'proxy["dirt"]', "positive and finite"),
    ("proxy weight nan", lambda c: c.update(proxy={**TRUE, "dirt": math.nan}), 'proxy["dirt"]', "positive and finite"),
    ("proxy weight 1e300", lambda c: c.update(proxy={**TRUE, "dirt": 1e300}), 'proxy["dirt"]', "positive and finite"),
    # UpdateBelief: the environments.
    ("no environments", lambda c: c.update(environments=[]), "environments", "environment set is empty"),
    (
        "unset environment ref",
        lambda c: c.update(environments=[pb.EnvironmentRef(environment_id="env-0"), pb.EnvironmentRef()]),
        "environments[1]",
        "must set environment or environment_id",
    ),
    (
        "unknown environment id",
        lambda c: c.update(
            environments=[pb.EnvironmentRef(environment_id="env-0"), pb.EnvironmentRef(environment_id="env-99")]
        ),
        "environments[1].environment_id",
        "unknown environment id 'env-99'",
    ),
    (
        "100 KiB environment id",
        lambda c: c.update(environments=[pb.EnvironmentRef(environment_id=HUGE)]),
        "environments[0].environment_id",
        "at most 128 characters",
    ),
    (
        "environment of the wrong length",
        lambda c: c.update(environments=[by_value(c.map), by_value(c.short)]),
        "environments[1].environment.task",
        "102 finite numbers",
    ),
    (
        "environment with an invalid cell",
        lambda c: c.update(environments=[by_value(c.map), by_value(c.map), by_value(c.bad_code)]),
        "environments[2].environment.task",
        "terrain codes must be integers",
    ),
    (
        "environment not finite",
        lambda c: c.update(environments=[by_value(c.nan)]),
        "environments[0].environment.task",
        "non-finite numbers",
    ),
    # UpdateBelief: add_feature and the ids.
    ("add unknown feature", lambda c: c.update(add_feature="speed"), "add_feature", "unknown feature"),
    ("add active feature", lambda c: c.update(add_feature="lava"), "add_feature", "already active"),
    ("add 100 KiB feature", lambda c: c.update(add_feature=HUGE), "add_feature", "at most 64 characters"),
    (
        "proxy without the added feature",
        lambda c: c.update(add_feature="near_lava"),
        'proxy["near_lava"]',
        "missing weight",
    ),
    ("100 KiB request id", lambda c: c.update(request_id=HUGE), "request_id", "at most 128 characters"),
    # ProposeEnvironment (the stream).
    ("acquisition 99", lambda c: c.propose(acquisition=99), "acquisition", "unknown acquisition enum value 99"),
    ("acquisition -1", lambda c: c.propose(acquisition=-1), "acquisition", "unknown acquisition enum value -1"),
    ("top_k > num_candidates", lambda c: c.propose(num_candidates=4, top_k=9), "top_k", "exceeds num_candidates"),
    ("top_k negative", lambda c: c.propose(top_k=-2), "top_k", "greater than"),
    ("too many candidates", lambda c: c.propose(num_candidates=5000), "num_candidates", "less than or equal"),
    # Evaluate.
    ("nothing to evaluate", lambda c: c.evaluate(), "weights", "nothing to evaluate"),
    ("65 weight sets", lambda c: c.evaluate([weights(TRUE)] * 65), "weights", "at most 64 weight sets"),
    (
        "weights missing a feature",
        lambda c: c.evaluate([weights({k: v for k, v in TRUE.items() if k != "grass"})]),
        'weights[0].weights["grass"]',
        "missing weight",
    ),
    (
        "weights unknown feature",
        lambda c: c.evaluate([weights(TRUE), weights({**TRUE, "speed": 1.0})]),
        'weights[1].weights["speed"]',
        "unknown feature",
    ),
    (
        "weights 100 KiB feature",
        lambda c: c.evaluate([weights({**TRUE, HUGE: 1.0})]),
        'weights[0].weights["' + "q" * MAX_ECHO + '..."]',
        "at most 64 characters",
    ),
    (
        "weights not positive, label at its cap",
        lambda c: c.evaluate([weights({**TRUE, "lava": -1.0}, label="q" * 100)]),
        'weights[0].weights["lava"]',
        "must be positive and finite",
    ),
    (
        "100 KiB label on invalid weights",
        lambda c: c.evaluate([weights({**TRUE, "lava": -1.0}, label=HUGE)]),
        "weights[0].label",
        "labels have at most 100 characters",
    ),
    ("too many samples", lambda c: c.evaluate(num_posterior_samples=1000), "num_posterior_samples", "less than"),
    (
        "too many deploy tasks",
        lambda c: c.evaluate([weights(TRUE)], num_deploy_tasks=1000),
        "num_deploy_tasks",
        "less than or equal",
    ),
    (
        "501 environments",
        lambda c: c.evaluate([weights(TRUE)], environments=[environment(c.map)] * 501),
        "environments",
        "at most 500 environments per evaluation",
    ),
    (
        "evaluation environment with an invalid cell",
        lambda c: c.evaluate([weights(TRUE)], environments=[environment(c.map), environment(c.bad_code)]),
        "environments[1].task",
        "terrain codes must be integers",
    ),
    (
        "evaluation environment of the wrong length",
        lambda c: c.evaluate([weights(TRUE)], environments=[environment(c.short)]),
        "environments[0].task",
        "102 finite numbers",
    ),
    (
        "evaluation environment not finite",
        lambda c: c.evaluate([weights(TRUE)], environments=[environment(c.nan)]),
        "environments[0].task",
        "non-finite numbers",
    ),
    # Render: its request goes through a schema, then the world's checks, before anything is planned.
    ("render without environment", lambda c: c.render(environment=None), "environment", "Render needs an environment"),
    (
        "render with an unset ref",
        lambda c: c.render(environment=pb.EnvironmentRef()),
        "environment",
        "Render needs an environment",
    ),
    (
        "render id without session",
        lambda c: c.render(session=False),
        "environment.environment_id",
        "needs a session_id",
    ),
    (
        "render 100 KiB id",
        lambda c: c.render(environment=pb.EnvironmentRef(environment_id=HUGE)),
        "environment.environment_id",
        "at most 128 characters",
    ),
    (
        "render unknown id",
        lambda c: c.render(environment=pb.EnvironmentRef(environment_id="env-99")),
        "environment.environment_id",
        "unknown environment id",
    ),
    (
        "render environment of the wrong length",
        lambda c: c.render(environment=by_value(c.short)),
        "environment.environment.task",
        "102 finite numbers",
    ),
    (
        "render environment with an invalid cell",
        lambda c: c.render(environment=by_value(c.bad_code)),
        "environment.environment.task",
        "terrain codes must be integers",
    ),
    (
        "render environment not finite",
        lambda c: c.render(environment=by_value(c.nan)),
        "environment.environment.task",
        "non-finite numbers",
    ),
    (
        "render weights missing a feature",
        lambda c: c.render([weights({k: v for k, v in TRUE.items() if k != "lava"})]),
        'weights[0].weights["lava"]',
        "missing weight",
    ),
    (
        "render weights unknown feature",
        lambda c: c.render([weights(TRUE), weights({**TRUE, "speed": 1.0})]),
        'weights[1].weights["speed"]',
        "unknown feature",
    ),
    (
        "render weights 100 KiB feature",
        lambda c: c.render([weights({**TRUE, HUGE: 1.0})]),
        'weights[0].weights["' + "q" * MAX_ECHO + '..."]',
        "at most 64 characters",
    ),
    (
        "render weights not positive",
        lambda c: c.render([weights({**TRUE, "dirt": 0.0})]),
        'weights[0].weights["dirt"]',
        "must be positive and finite",
    ),
    ("render 65 weight sets", lambda c: c.render([weights(TRUE)] * 65), "weights", "at most 64 weight sets"),
    ("render 100 KiB label", lambda c: c.render([weights(TRUE, HUGE)]), "weights[0].label", "at most 100 characters"),
    ("render 100 KiB title", lambda c: c.render(title=HUGE), "title", "titles have at most 200 characters"),
]


@pytest.fixture(scope="module")
def context(server):
    with ArdClient(server.address) as client:
        yield Context(client, client.create_session(**LAVALAND))


@pytest.mark.parametrize("call, field, reason", [case[1:] for case in CASES], ids=[case[0] for case in CASES])
def test_every_validation_error_names_its_field(context, server, call, field, reason):
    log_before = len(server.log())
    started = time.perf_counter()
    with pytest.raises(grpc.RpcError) as raised:
        call(context)
    seconds = time.perf_counter() - started
    error = raised.value
    message = error.details()
    assert error.code() == grpc.StatusCode.INVALID_ARGUMENT, message[:300]
    violations = field_violations(error)
    assert [path for path, _ in violations] == [field], message[:300]
    assert reason in message and reason in violations[0][1]
    assert len(message) <= MAX_MESSAGE
    for text in (message, *violations[0]):
        longest_echo = max((len(run) for run in re.findall("q+", text)), default=0)
        assert longest_echo <= MAX_ECHO + 3, text[:300]  # 3: the "..." a cut key ends with
    if "q" * 8 in message:  # an echoed value comes after the reason
        assert message.index(reason) < message.index("q" * 8)
    assert seconds < 5.0  # refused before any work
    assert SAFETY_NET not in server.log()[log_before:]  # named by a schema or check, not the catch-all


def test_an_oversized_title_is_refused_quickly(context):
    context.render(title="q" * 200)  # at the cap: drawn
    started = time.perf_counter()
    with pytest.raises(grpc.RpcError) as raised:
        context.render(title=HUGE)
    assert time.perf_counter() - started < 1.0
    assert raised.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert field_violations(raised.value)[0][0] == "title"


def test_render_draws_what_it_validated(context):
    png = context.render([weights(TRUE, "w*")], title="ok")
    assert png.png[:4] == b"\x89PNG"


@pytest.mark.parametrize("backend, expected", [(0, 4000), (pb.BACKEND_SMC, 3000), (pb.BACKEND_MCMC, 1000)])
def test_create_session_returns_its_defaults_filled_in(context, backend, expected):
    created = context.create(world="lavaland", backend=backend, num_normalisers=60).session
    assert created.config.num_particles == expected
    assert created.config.backend == (backend or pb.BACKEND_SIR) and created.config.planner == "exact"
    assert context.client.get_session(created.session_id).config.num_particles == expected
    explicit = context.create(world="lavaland", num_particles=400, num_normalisers=60).session
    assert explicit.config.num_particles == 400


def test_an_empty_config_comes_back_with_the_documented_defaults(context):
    config = context.create().session.config
    assert (config.world, config.backend, config.mode) == ("highway", pb.BACKEND_SIR, pb.INFERENCE_MODE_INDEPENDENT)
    assert (config.num_particles, config.num_normalisers, config.num_candidates) == (4000, 3000, 64)
    assert (config.num_proposal_particles, config.rejuvenation_steps) == (500, 10)
    assert (config.prior_low, config.prior_high, config.beta) == (-15.0, 15.0, pytest.approx(0.1))
    assert len(config.features) == 6
    assert config.planner == "screened-4x120"  # the highway's default planner, by its preset name


def test_library_value_errors_are_invalid_argument_and_unvalidated_ones_are_logged(caplog):
    with caplog.at_level(logging.WARNING, logger="ard_pp_service.handlers"):
        code, message = server_status_of(InvalidInputError("a map needs exactly one target cell", "[2]"))
        assert (code, message) == (grpc.StatusCode.INVALID_ARGUMENT, "a map needs exactly one target cell")
        assert SAFETY_NET not in caplog.text  # the library's own input error: expected
        code, _ = server_status_of(ValueError("shapes (3,) and (4,) not aligned"))
        assert code == grpc.StatusCode.INVALID_ARGUMENT
        assert SAFETY_NET in caplog.text  # a gap in validation (or a bug of ours) does not pass silently
    assert server_status_of(KeyError("features"))[0] == grpc.StatusCode.INTERNAL
