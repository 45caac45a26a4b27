"""Which posterior sample decides the designer-baseline worst case where it enters lava (Lavaland).

For a few snapshots of `benchmarks/deploy_experiment.py`'s stored runs (replayed as that script does,
the same S samples), the worst case with the designer baseline is planned on the lava maps; on each
map whose plan enters lava, the sample attaining min_s r_s is described: its log weights and the rank
of its target weight among the S samples (0: the largest). Writes designer_diagnosis.json next to the
benchmark's results.

    python -m benchmarks.deploy_designer_diagnosis
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from typing import Any

import numpy as np

from ard_pp import design
from ard_pp.deploy import DeployObjective, designer_features, plan_deployment
from ard_pp.env import make_world
from benchmarks import deploy_experiment

OUT = os.path.join("benchmarks", "results", "deploy_lavaland")
SNAPSHOTS = (("independent/max_info/seed0", 5), ("independent/max_info/seed3", 5), ("independent/random/seed6", 2))


def main() -> int:
    logging.getLogger("ard_pp.env.lavaland_deploy").setLevel(logging.ERROR)  # exactness warnings: e^±15 weights
    world = make_world("lavaland")
    setup = deploy_experiment.SETUPS["lavaland"]
    with open(os.path.join(OUT, "runs.json")) as handle:
        runs = json.load(handle)["runs"]
    planner = setup.preset.planner_config(world)
    risky = deploy_experiment.risky_lavaland_maps(world, setup.num_risky, planner)
    features = list(world.features)
    report: dict[str, Any] = {"date": time.strftime("%Y-%m-%d"), "snapshots": {}}
    for key, count in SNAPSHOTS:
        session = deploy_experiment.replay_snapshots(runs[key], setup.preset, world, (count,))[count]
        samples = design.posterior_weight_samples(session, setup.num_samples)
        reference = designer_features(session.evidence.observations)
        target_rank = np.argsort(np.argsort(-samples[:, features.index("target")]))
        deciding = []
        for task in risky:
            plan = plan_deployment(world, DeployObjective("worst_case", baseline="designer"), samples, task,
                                   baseline_features=reference)  # fmt: skip
            if plan.violations["lava"]:
                deciding.append(int(np.argmin(plan.returns - plan.baselines)))
        chosen = np.log(samples[deciding])
        report["snapshots"][f"{key}/{count}"] = {
            "designer_features": dict(zip(features, reference.tolist())),
            "lava_maps_entered": len(deciding),
            "deciding_sample_median_log_weights": dict(zip(features, np.median(chosen, axis=0).tolist())),
            "samples_median_log_weights": dict(zip(features, np.median(np.log(samples), axis=0).tolist())),
            "deciding_sample_median_target_rank": float(np.median(target_rank[deciding])),
            "share_deciding_with_largest_target_weight": float(np.mean(target_rank[deciding] == 0)),
            "share_samples_lava_cheaper_than_dirt": float(
                np.mean(samples[:, features.index("lava")] < samples[:, features.index("dirt")])
            ),
        }
        print(key, count, json.dumps(report["snapshots"][f"{key}/{count}"]))
    with open(os.path.join(OUT, "designer_diagnosis.json"), "w") as handle:
        json.dump(report, handle, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
