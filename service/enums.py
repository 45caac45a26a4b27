"""The wire's closed sets (proto enums) <-> the names the library and users type ("sir", "joint", ...)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import cast

from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.errors import InvalidArgument, echo

BACKENDS = {"sir": pb.BACKEND_SIR, "smc": pb.BACKEND_SMC, "mcmc": pb.BACKEND_MCMC, "rwm": pb.BACKEND_RWM}
MODES = {"independent": pb.INFERENCE_MODE_INDEPENDENT, "joint": pb.INFERENCE_MODE_JOINT}
ACQUISITIONS = {
    "max_info": pb.ACQUISITION_MAX_INFO,
    "random": pb.ACQUISITION_RANDOM,
    "difficult": pb.ACQUISITION_DIFFICULT,
    "violations": pb.ACQUISITION_VIOLATIONS,
}
# ard_pp.deploy's objective kinds and baselines (docs/deploy.md).
DEPLOY_KINDS = {
    "mean": pb.DEPLOY_OBJECTIVE_KIND_MEAN,
    "map": pb.DEPLOY_OBJECTIVE_KIND_MAP,
    "worst_case": pb.DEPLOY_OBJECTIVE_KIND_WORST_CASE,
    "soft_worst_case": pb.DEPLOY_OBJECTIVE_KIND_SOFT_WORST_CASE,
    "broil": pb.DEPLOY_OBJECTIVE_KIND_BROIL,
    "worst_case_stepwise": pb.DEPLOY_OBJECTIVE_KIND_WORST_CASE_STEPWISE,
    "soft_worst_case_stepwise": pb.DEPLOY_OBJECTIVE_KIND_SOFT_WORST_CASE_STEPWISE,
}
BETA_PRIOR_SHAPES = {"log-uniform": pb.BETA_PRIOR_SHAPE_LOG_UNIFORM, "log-normal": pb.BETA_PRIOR_SHAPE_LOG_NORMAL}
DEPLOY_BASELINES = {
    "optimum": pb.DEPLOY_BASELINE_OPTIMUM,
    "none": pb.DEPLOY_BASELINE_NONE,
    "designer": pb.DEPLOY_BASELINE_DESIGNER,
}
DEPLOY_SCALES = {"none": pb.DEPLOY_SCALE_NONE, "designer": pb.DEPLOY_SCALE_DESIGNER}


def to_wire[E: int](table: Mapping[str, E], value: str | int, what: str) -> E:
    """The enum number of a name (or a number passed through).

    Raises:
      InvalidArgument: an unknown name, listing the known ones.
    """
    if isinstance(value, int):
        # Proto3 enums are open: any number is a wire value of the enum (the receiver checks it).
        return cast(E, value)
    if value not in table:
        raise InvalidArgument(f"unknown {what} {echo(value)}; known: {list(table)}", what)
    return table[value]


def from_wire(table: Mapping[str, int], value: int, what: str, field: str = "") -> str | None:
    """The name of an enum number; None for 0 (UNSPECIFIED: the default).

    Args:
      field: the request field it came from (`config.backend`), named in the error.

    Raises:
      InvalidArgument: a number the service does not know (a newer client's value).
    """
    if value == 0:
        return None
    for name, number in table.items():
        if number == value:
            return name
    known = {name: number for name, number in table.items()}
    raise InvalidArgument(f"unknown {what} enum value {value}; known: {known}", field or what)
