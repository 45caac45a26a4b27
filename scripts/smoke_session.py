"""A short design loop against a freshly installed ard-pp, for environments other than the dev one.

Run it from outside the source tree (so the installed package is what gets imported):

    cd /tmp && /path/to/venv/bin/python /path/to/ard-pp/scripts/smoke_session.py

Starts `ard serve` from the installed package, then creates a session, takes two proxies, asks for
a max-info proposal, evaluates and renders, and checks the installed .proto is shipped. Then starts
`ard studio` over that service and fetches its page, a vendored file and the worlds (the front end
ships inside the wheel; the studio's web stack works at the installed versions).
"""

from __future__ import annotations

import importlib.resources
import json
import os
import subprocess
import sys
import tempfile
import urllib.request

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
            smoke_studio(server.address, folder)
        finally:
            server.stop()
    print(f"smoke session ok (ard-pp {ard_pp.__version__}, python {sys.version.split()[0]})")
    return 0


def smoke_studio(service: str, home: str) -> None:
    """`ard studio --service SERVICE` from the installed package: its page, uPlot and the worlds."""
    ard = os.path.join(os.path.dirname(sys.executable), "ard")
    command = [ard, "studio", "--service", service, "--port", "0", "--home", home, "--admin-token", "smoke-token"]
    studio = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=home)
    try:
        assert studio.stdout is not None
        for line in studio.stdout:
            if line.startswith("ard studio serving on "):
                address = line.split()[-1]
                break
        else:
            raise AssertionError("ard studio ended before serving")
        base = f"http://{address}"
        page = urllib.request.urlopen(f"{base}/", timeout=30).read().decode()
        assert "<script" in page and "app.js" in page, "the studio's page is not in the wheel"
        chart = urllib.request.urlopen(f"{base}/vendor/uPlot.esm.js", timeout=30).read()
        assert b"uPlot" in chart, "the vendored chart library is not in the wheel"
        request = urllib.request.Request(f"{base}/api/worlds", headers={"Authorization": "Bearer smoke-token"})
        worlds = json.load(urllib.request.urlopen(request, timeout=30))["worlds"]
        assert {"highway", "lavaland"} <= {w["name"] for w in worlds}, worlds
    finally:
        studio.terminate()
        studio.wait(timeout=30)


if __name__ == "__main__":
    sys.exit(main())
