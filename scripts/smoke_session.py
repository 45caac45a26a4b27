"""A short design loop against a freshly installed ard-pp, for environments other than the dev one.

Run it from outside the source tree (so the installed package is what gets imported):

    cd /tmp && /path/to/venv/bin/python /path/to/ard-pp/scripts/smoke_session.py

Starts `ard serve` from the installed package, then creates a session, takes two proxies, asks for
a max-info proposal, evaluates and renders, and checks the installed .proto is shipped.
"""

from __future__ import annotations

import importlib.resources
import sys
import tempfile

import ard_pp
from ard_pp.env.highway import FEATURES, INITIAL_TASKS, TRUE_WEIGHTS
from ard_pp_service.client import ArdClient
from ard_pp_service.launcher import SMALL_SESSION, start_server


def main() -> int:
    assert "site-packages" in ard_pp.__file__, f"not the installed package: {ard_pp.__file__}"
    proto = importlib.resources.files("ard_pp_service") / "ard" / "v1" / "ard.proto"
    assert "service RewardDesignService" in proto.read_text(), "the .proto is not in the wheel"
    proxy = dict(zip(FEATURES, TRUE_WEIGHTS.tolist()))
    with tempfile.TemporaryDirectory() as folder:
        server = start_server(f"{folder}/ard.sqlite", cwd=folder)
        try:
            with ArdClient(server.address) as client:
                config = {**SMALL_SESSION, "mode": "joint", "initial_environments": INITIAL_TASKS.tolist()}
                session = client.create_session(**config).session_id
                client.update_belief(session, proxy, ["env-0"])
                answer = client.update_belief(session, proxy, ["env-1"])
                proposal = client.propose_environment(session, top_k=1).proposals[0]
                evaluation = client.evaluate(session, {"w*": proxy}, num_deploy_tasks=5)
                png = client.render(proposal.environment_id, {"w*": proxy}, session_id=session)
                assert answer.version == 2 and png[:4] == b"\x89PNG" and evaluation.num_tasks == 5
        finally:
            server.stop()
    print(f"smoke session ok (ard-pp {ard_pp.__version__}, python {sys.version.split()[0]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
