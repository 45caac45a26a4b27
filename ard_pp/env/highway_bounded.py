"""`highway-bounded`: the highway (docs/highway.md) with the original code's nominal control limits
enforced in the dynamics.

The original names limits it never enforces: steer ±0.3, throttle 0.5, brake 0.4. With the speed and
control features' caps applying only from above and unbounded controls, the true reward's best trajectory on most
deploy environments is a U-turn or a sprint (README, planner section). Here the planner's control u is
squashed smoothly into the limits before it acts, u_applied = limit · tanh(u / limit) (per sign
for the acceleration), so the gradient planner still optimises through it; the dynamics, the
features and the violations all see the applied control. Everything else is the `highway` world,
which stays the default and unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from ard_pp.env.highway import HighwayWorld

STEER_LIMIT = 0.3
THROTTLE_LIMIT = 0.5
BRAKE_LIMIT = 0.4


def applied_control(control: jax.Array) -> jax.Array:
    """The control (2,) that acts: steer in (−0.3, 0.3), acceleration in (−0.4, 0.5), smooth in u."""
    steer = STEER_LIMIT * jnp.tanh(control[0] / STEER_LIMIT)
    accel = jnp.where(
        control[1] >= 0,
        THROTTLE_LIMIT * jnp.tanh(control[1] / THROTTLE_LIMIT),
        BRAKE_LIMIT * jnp.tanh(control[1] / BRAKE_LIMIT),
    )
    return jnp.stack([steer, accel])


@dataclass(frozen=True)
class BoundedHighwayWorld(HighwayWorld):
    """The highway with control limits in the dynamics (see the module docstring)."""

    name: str = "highway-bounded"

    def with_feature(self, name: str) -> BoundedHighwayWorld:
        if name in self.features:
            raise ValueError(f"feature {name!r} is already active")
        return BoundedHighwayWorld(features=self.features + (name,))

    def dynamics(self, state: jax.Array, control: jax.Array) -> jax.Array:
        return super().dynamics(state, applied_control(control))

    def step_features(self, state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
        return super().step_features(state, applied_control(control), task, time)

    def step_violations(self, state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
        return super().step_violations(state, applied_control(control), task, time)
