"""Denser, faster traffic than the demonstrations were driven in: the `dense` world and the ground-truth
benchmark's harder held-out traffic.

A learner that only copies what it saw (behaviour cloning) meets states here that its data never
held; one that recovered the reward should still drive well. Only the traffic changes, never the
road, the car or the sensors, so features and rewards mean the same as in the demonstrations.
"""

from __future__ import annotations

import dataclasses

from irldrive.sim.params import SimParams

HARDER_SPAWN_PROBABILITY = 1.0
"""Every car slot always holds a car (the defaults: 0.8)."""
HARDER_SPEED_FRACTIONS = (11.0 / 15.0, 14.0 / 15.0)
"""Other cars drive at these fractions of the agent's speed: 11-14 m/s at the default 15 m/s (the
defaults: 8-12 m/s). Closer to the agent's speed, a car takes longer to pass, so the agent spends
longer beside it with fewer lanes open."""
HARDER_RESPAWN_MIN_FRACTION = 0.5
"""A passed car reappears between half the environment length and its whole (30-60 m at the
defaults; the defaults: 0.7, i.e. 42-60 m)."""
HARDER_INITIAL_MIN_AHEAD_FRACTION = 0.25
"""At reset, cars start from a quarter of the environment length ahead (15 m; the defaults: 20 m)."""


def harder_traffic(params: SimParams) -> SimParams:
    """`params` with the traffic of this module: every slot filled, cars at 11/15-14/15 of the agent's
    speed, respawning 0.5-1.0 env_length ahead as soon as passed, starting from 0.25 env_length ahead."""
    low, high = (f * params.speed for f in HARDER_SPEED_FRACTIONS)
    # A passed car's slot respawns as soon as the car leaves the road (its front behind the agent's
    # centre; the defaults wait until it is 10 m behind), so every slot always holds a car.
    respawn_behind = params.respawn_behind
    if params.passed_cars_leave:
        respawn_behind = min(respawn_behind, 0.5 * params.car_length)
    return dataclasses.replace(
        params,
        respawn_behind=respawn_behind,
        spawn_probability=HARDER_SPAWN_PROBABILITY,
        car_speed_min=low,
        car_speed_max=high,
        respawn_min_fraction=HARDER_RESPAWN_MIN_FRACTION,
        initial_min_ahead=min(
            params.initial_min_ahead, HARDER_INITIAL_MIN_AHEAD_FRACTION * params.env_length
        ),
    )
