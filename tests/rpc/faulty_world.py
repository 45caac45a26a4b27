"""A Lavaland WorldService that misbehaves on purpose, for the fault tests (never shipped).

    python tests/rpc/faulty_world.py --fault nan|shape|names|slow|renamed [--delay S] [--log FILE] [--port P]

Describe and GetEnvironments answer correctly (except that `renamed` describes itself under
another name: a different world on a known endpoint); Plan answers NaN sums, too few numbers, wrong
feature names, or (slow) sleeps before answering. Every Plan call is logged to --log as
"start <monotonic time>" and "end <time>" lines.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

import numpy as np

from ard_pp.env import make_world
from ard_pp_service.world_server import WorldServicer, build_world_server


class FaultyWorld(WorldServicer):
    def __init__(self, world, fault: str, delay: float, log: str | None) -> None:
        super().__init__(world)
        self.fault, self.delay, self.log = fault, delay, log
        self._log_lock = threading.Lock()

    def _note(self, what: str) -> None:
        if self.log:
            with self._log_lock, open(self.log, "a") as handle:
                handle.write(f"{what} {time.monotonic():.3f}\n")

    def DescribeWorld(self, request, context):
        reply = super().DescribeWorld(request, context)
        if self.fault == "renamed":
            reply.name = "lavaland-renamed"
        return reply

    def Plan(self, request, context):
        self._note("start")
        try:
            if self.fault == "slow":
                time.sleep(self.delay)
            for block in super().Plan(request, context):
                if self.fault == "nan":
                    block.feature_sums[0] = float("nan")
                elif self.fault == "shape":
                    del block.feature_sums[-1]
                elif self.fault == "names":
                    block.features[0] = "not_a_feature"
                yield block
        finally:
            self._note("end")


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--fault", choices=["nan", "shape", "names", "slow", "renamed"], required=True)
    parser.add_argument("--delay", type=float, default=5.0)
    parser.add_argument("--log", default=None)
    parser.add_argument("--port", type=int, default=0)
    args = parser.parse_args()
    np.seterr(all="ignore")
    servicer = FaultyWorld(make_world("lavaland"), args.fault, args.delay, args.log)
    server, port = build_world_server(servicer, "127.0.0.1", args.port)
    server.start()
    sys.stdout.write(f"faulty world ({args.fault}) serving on 127.0.0.1:{port}\n")
    sys.stdout.flush()
    server.wait_for_termination()
    return 0


if __name__ == "__main__":
    sys.exit(main())
