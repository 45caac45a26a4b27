"""A tiny WorldService, served in the test's own process, that records what the service asks of it.

Its environments hold doubles that float32 cannot represent (0.1 + 1e-9), two of its candidates
are equal in float32, and it plans with a closed form (the feature sums are the weighted
environment fields), so tests can check exactly which environments and weights arrive, and how
often the service describes the world and fetches its sets.
"""

from __future__ import annotations

import threading
from concurrent import futures

import grpc
import numpy as np

from ard_pp_service.ard.v1 import world_pb2 as wpb
from ard_pp_service.ard.v1 import world_pb2_grpc

FEATURES = ("f0", "f1")
EXTRA_FEATURES = ("f2",)
FIELDS = ("x", "y")
TINY = 0.1 + 1e-9  # float32 cannot tell it from 0.1
INITIAL = np.array([[TINY, 1.0], [0.5, 2.0]])
CANDIDATES = np.array([[0.1, 1.0], [TINY, 1.0], [0.3, 0.7]])  # rows 0 and 1 are equal in float32


class PreciseWorld(world_pb2_grpc.WorldServiceServicer):
    """Records every call: `calls` (method names in order) and `planned` (per Plan request, the
    environments it resolved as float64, how they came, the weights and the features)."""

    def __init__(self, initial: np.ndarray = INITIAL, name: str = "precise") -> None:
        self.sets = {wpb.ENVIRONMENT_SET_INITIAL: initial, wpb.ENVIRONMENT_SET_CANDIDATE: CANDIDATES}
        self.name = name
        self.calls: list[str] = []
        self.planned: list[dict[str, object]] = []
        self._lock = threading.Lock()

    def _note(self, method: str) -> None:
        with self._lock:
            self.calls.append(method)

    def DescribeWorld(self, request, context):
        self._note("DescribeWorld")
        return wpb.DescribeWorldResponse(
            name=self.name,
            features=FEATURES,
            extra_features=EXTRA_FEATURES,
            environment_fields=FIELDS,
            violation_names=["v"],
            num_initial_environments=len(self.sets[wpb.ENVIRONMENT_SET_INITIAL]),
            num_candidate_environments=len(CANDIDATES),
            num_deploy_environments=0,
            reward_min=-1.0,
        )

    def GetEnvironments(self, request, context):
        self._note("GetEnvironments")
        tasks = self.sets[request.environment_set]
        page = tasks[request.offset : request.offset + (request.limit or 1)]
        return wpb.GetEnvironmentsResponse(offset=request.offset, count=len(page), values=page.ravel())

    def Plan(self, request, context):
        self._note("Plan")
        source = request.environments
        if source.WhichOneof("source") == "indices":
            indices = list(source.indices.indices)
            tasks = self.sets[source.indices.environment_set][indices]
            how = ("indices", source.indices.environment_set, indices)
        else:
            tasks = np.asarray(source.values.values, np.float64).reshape(-1, len(FIELDS))
            how = ("values",)
        weights = np.asarray(request.weights, np.float64).reshape(-1, len(request.features))
        with self._lock:
            self.planned.append({"tasks": tasks, "how": how, "weights": weights, "features": list(request.features)})
        if request.layout == wpb.PLAN_LAYOUT_PRODUCT:
            rows = [(w, t) for t in tasks for w in weights]
        else:
            rows = list(zip(weights, tasks))
        sums = [[w[i] * t[i % len(FIELDS)] for i in range(len(w))] for w, t in rows]
        yield wpb.PlanResponse(
            first_row=0,
            num_rows=len(rows),
            features=request.features,
            feature_sums=np.ravel(sums),
            violation_counts=[0.0] * len(rows),
        )


def serve(servicer: PreciseWorld, port: int) -> grpc.Server:
    """`servicer` on 127.0.0.1:`port`, started."""
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=2), options=[("grpc.so_reuseport", 0)])
    world_pb2_grpc.add_WorldServiceServicer_to_server(servicer, server)
    server.add_insecure_port(f"127.0.0.1:{port}")
    server.start()
    return server
