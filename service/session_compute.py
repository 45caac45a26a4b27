"""What an update computes, the same on the server's threads and in its computing process."""

from __future__ import annotations

import numpy as np

from ard_pp import design
from ard_pp.executors import Executor
from ard_pp.validation import weights_by_name
from ard_pp_service.schemas import UpdateSpec


def apply_update(state: design.DesignSession, spec: UpdateSpec, executor: Executor) -> design.DesignSession:
    """`state` after the designer's answer `spec` (a feature added first, if it names one)."""
    if spec.add_feature:
        state = design.add_feature(state, spec.add_feature, reinfer=False, executor=executor)
    proxy = weights_by_name(state.world, spec.proxy)
    return design.update(state, proxy, np.array(spec.tasks, np.float32), executor=executor)
