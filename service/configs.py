"""A session's spec (the wire's settings, validated) as the library's design configuration."""

from __future__ import annotations

from ard_pp import design
from ard_pp.acquire import AcquisitionConfig
from ard_pp.env import World
from ard_pp.infer import NUTSConfig, RWMConfig, SIRConfig, SMCConfig
from ard_pp.model import ModelConfig
from ard_pp_service.schemas import SessionSpec, planner_named


def design_config(spec: SessionSpec, world: World) -> design.DesignConfig:
    """The library configuration of a session spec on its resolved `world` (`spec.make_world`)."""
    if spec.backend == "sir":
        inference: SIRConfig | SMCConfig | NUTSConfig | RWMConfig = SIRConfig(
            num_particles=spec.num_particles or 4000, rejuvenation_steps=spec.rejuvenation_steps
        )
    elif spec.backend == "smc":
        inference = SMCConfig(num_particles=spec.num_particles or SMCConfig().num_particles)
    elif spec.backend == "mcmc":
        inference = NUTSConfig(num_draws=spec.num_particles or 1000)
    else:
        inference = RWMConfig(num_draws=spec.num_particles or 40_000)
    return design.DesignConfig(
        world=world,
        planner=planner_named(spec.planner, world),  # the session's preset
        model=ModelConfig(
            beta=spec.beta,
            prior_low=spec.prior_low,
            prior_high=spec.prior_high,
            num_normalisers=spec.num_normalisers,
            mode=spec.mode,
            beta_prior=spec.beta_prior.library() if spec.beta_prior is not None else None,
        ),
        inference=inference,
        acquisition=AcquisitionConfig(num_candidates=spec.num_candidates, num_particles=spec.num_proposal_particles),
    )
