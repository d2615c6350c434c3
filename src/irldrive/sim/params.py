"""SimParams: every constant of the simulator, frozen and hashable.

It is also a JAX pytree whose leaves are the `DATA_FIELDS` (the lane width and the traffic's
densities, speeds and distances), the rest its static structure. Passed to a compiled function as an
ordinary argument, one compilation serves every value of those fields: the worlds of a transfer
study, the harder traffic of a benchmark, the dense traffic of training. The other fields shape the
program (counts, angles) or are folded into tables computed on the host in float64 (the motion per
action, the sensors' bins), so each of their values compiles its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import jax

# Sensor 0 straight ahead; 1..6 at 15..90 degrees to the right (negative angles, y points left);
# 7..12 at 15..90 degrees to the left.
DEFAULT_SENSOR_ANGLES_DEG: tuple[float, ...] = (
    0.0,
    -15.0, -30.0, -45.0, -60.0, -75.0, -90.0,
    15.0, 30.0, 45.0, 60.0, 75.0, 90.0,
)  # fmt: skip


DATA_FIELDS: tuple[str, ...] = (
    "lane_width",
    "car_speed_min",
    "car_speed_max",
    "spawn_probability",
    "initial_min_ahead",
    "respawn_min_fraction",
    "respawn_behind",
)
"""The fields that are a compiled program's data, not its structure (the module docstring). Inside
a traced function they are float32 tracers: use them in jnp arithmetic only."""

SENSOR_TARGETS = ("all", "cars", "walls")
"""What a sensor's ray may stop at (`SimParams.sensor_targets`)."""


@dataclass(frozen=True)
class SimParams:
    """Geometry, dynamics, traffic and sensing of the highway. Units: metres, seconds, radians.

    x runs along the road, y to the left; heading 0 points along +x. Lane 0 is the rightmost, next to
    the wall at y = 0; the left wall is at y = n_lanes * lane_width.
    """

    n_lanes: int = 3
    """Number of lanes."""
    lane_width: float = 4.0
    """Width of one lane (m)."""
    env_length: float = 60.0
    """The paper's "environment length" L (m): cars live within L ahead of the agent."""
    sensor_range_fraction: float = 0.64
    """Sensor range as a fraction of env_length (the paper: 64%)."""
    n_bins: int = 16
    """Equal-width distance bins per sensor."""
    n_sensors: int = 13
    """Number of ray sensors; must equal len(sensor_angles_deg)."""
    sensor_angles_deg: tuple[float, ...] = DEFAULT_SENSOR_ANGLES_DEG
    """Angle of each sensor relative to the car's heading (degrees, positive = left)."""
    sensor_targets: tuple[str, ...] = ()
    """What each sensor's ray stops at: "all" (the first wall or car: the paper's sensors), "cars" or
    "walls" (a ray that meets none within range reads the full range). Empty (the default): every
    sensor "all". With the 13 angles twice, the first 13 "cars" and the last 13 "walls" (26 sensors,
    416 features), the features tell a car from a wall, which the paper's do not."""
    car_length: float = 4.5
    """Length of every car (m)."""
    car_width: float = 1.8
    """Width of every car (m)."""
    wheelbase: float = 2.7
    """Distance between the axles of the agent's single-track model (m)."""
    speed: float = 15.0
    """The agent's constant speed (m/s)."""
    dt: float = 0.1
    """Time step (s)."""
    steer_angle: float = math.pi / 12
    """Front-wheel angle of the steer-left action; steer-right is its negative (rad)."""
    max_cars: int = 2
    """Other cars on the road; each keeps its own lane, so at most n_lanes - 1."""
    car_speed_min: float = 8.0
    """Slowest other car (m/s)."""
    car_speed_max: float = 12.0
    """Fastest other car (m/s); below the agent's speed, so the agent overtakes."""
    spawn_probability: float = 0.8
    """Chance that a car slot holds a car at reset and after each respawn."""
    initial_min_ahead: float = 20.0
    """At reset, cars are placed between this distance and env_length ahead of the agent (m)."""
    respawn_min_fraction: float = 0.7
    """A car left behind reappears between this fraction of env_length and env_length ahead."""
    respawn_behind: float = 10.0
    """A car slot this far behind the agent's centre (m) counts as left behind and respawns ahead."""
    passed_cars_leave: bool = True
    """A car whose front falls behind the agent's centre leaves the road at once: no sensor, collision
    test or drawing sees it again, and its slot respawns ahead as usual (respawn_behind), so traffic
    stays as dense. Why: the 13 rays span -90..+90 degrees from the centre, so such a car is invisible
    to every sensor, and a memoryless policy on the features cannot avoid cutting back into it; the
    paper's cars only ever "appear in front of the agent". False keeps it on the road until respawn."""
    max_steps: int = 300
    """Episodes are cut (truncated) after this many steps."""
    start_lane: int = -1
    """Lane the agent starts in at reset; -1 draws it uniformly."""

    def __post_init__(self) -> None:
        positive = {
            "lane_width": self.lane_width,
            "env_length": self.env_length,
            "sensor_range_fraction": self.sensor_range_fraction,
            "car_length": self.car_length,
            "car_width": self.car_width,
            "wheelbase": self.wheelbase,
            "speed": self.speed,
            "dt": self.dt,
            "car_speed_min": self.car_speed_min,
            "respawn_behind": self.respawn_behind,
        }
        for name, value in positive.items():
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"SimParams.{name} must be a positive finite number, got {value!r}")
        if not isinstance(self.passed_cars_leave, bool):
            raise ValueError(
                f"SimParams.passed_cars_leave must be true or false, got {self.passed_cars_leave!r}"
            )
        for name in ("n_lanes", "n_bins", "n_sensors", "max_steps"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ValueError(f"SimParams.{name} must be an integer >= 1, got {value!r}")
        if not isinstance(self.sensor_angles_deg, tuple):
            object.__setattr__(self, "sensor_angles_deg", tuple(float(a) for a in self.sensor_angles_deg))
        if len(self.sensor_angles_deg) != self.n_sensors:
            raise ValueError(
                f"SimParams.sensor_angles_deg has {len(self.sensor_angles_deg)} angles but "
                f"n_sensors is {self.n_sensors}"
            )
        if not isinstance(self.sensor_targets, tuple):
            object.__setattr__(self, "sensor_targets", tuple(self.sensor_targets))
        if self.sensor_targets and len(self.sensor_targets) != self.n_sensors:
            raise ValueError(
                f"SimParams.sensor_targets has {len(self.sensor_targets)} entries but n_sensors is "
                f"{self.n_sensors} (or leave it empty: every sensor sees walls and cars)"
            )
        bad = [t for t in self.sensor_targets if t not in SENSOR_TARGETS]
        if bad:
            raise ValueError(
                f"SimParams.sensor_targets: expected each of {', '.join(map(repr, SENSOR_TARGETS))}, got {bad[0]!r}"
            )
        if any(not math.isfinite(a) or abs(a) > 180 for a in self.sensor_angles_deg):
            raise ValueError("SimParams.sensor_angles_deg must hold finite angles in [-180, 180]")
        if not (isinstance(self.max_cars, int) and 0 <= self.max_cars <= self.n_lanes - 1):
            raise ValueError(
                f"SimParams.max_cars must be an integer in [0, n_lanes - 1] = [0, {self.n_lanes - 1}] "
                f"(each car keeps its own lane and one lane always stays free), got {self.max_cars!r}"
            )
        if not (self.car_speed_min <= self.car_speed_max < self.speed):
            raise ValueError(
                "SimParams.car_speed_max must lie in [car_speed_min, speed): other cars are slower than "
                f"the agent, got car_speed_min={self.car_speed_min}, car_speed_max={self.car_speed_max}, "
                f"speed={self.speed}"
            )
        if not (0.0 <= self.spawn_probability <= 1.0):
            raise ValueError(f"SimParams.spawn_probability must lie in [0, 1], got {self.spawn_probability}")
        if not (0.0 < self.respawn_min_fraction <= 1.0):
            raise ValueError(
                f"SimParams.respawn_min_fraction must lie in (0, 1], got {self.respawn_min_fraction}"
            )
        if not (0.0 <= self.initial_min_ahead <= self.env_length):
            raise ValueError(
                f"SimParams.initial_min_ahead must lie in [0, env_length], got {self.initial_min_ahead}"
            )
        if not (0.0 < self.steer_angle < math.pi / 2):
            raise ValueError(f"SimParams.steer_angle must lie in (0, pi/2), got {self.steer_angle}")
        if not (-1 <= self.start_lane < self.n_lanes):
            raise ValueError(
                f"SimParams.start_lane must be -1 (random) or in [0, n_lanes), got {self.start_lane}"
            )
        if self.car_width >= self.lane_width:
            raise ValueError(
                f"SimParams.car_width ({self.car_width}) must be smaller than lane_width ({self.lane_width})"
            )
        for name in DATA_FIELDS:  # an int would be a program of its own, with integer arithmetic
            object.__setattr__(self, name, float(getattr(self, name)))

    @property
    def road_width(self) -> float:
        """Distance between the two walls (m)."""
        return self.n_lanes * self.lane_width

    @property
    def sensor_range(self) -> float:
        """Maximum sensor reading R (m): 0.64 * 60 = 38.4 by default."""
        return self.sensor_range_fraction * self.env_length

    @property
    def bin_width(self) -> float:
        """Width of one distance bin (m): R / 16 = 2.4 by default."""
        return self.sensor_range / self.n_bins

    @property
    def n_features(self) -> int:
        """Length of the binary feature vector phi: n_sensors * n_bins = 208 by default."""
        return self.n_sensors * self.n_bins

    def sensor_target(self, k: int) -> str:
        """What sensor k's ray stops at: "all", "cars" or "walls" (`sensor_targets`)."""
        return self.sensor_targets[k] if self.sensor_targets else "all"

    @property
    def sensor_angles(self) -> tuple[float, ...]:
        """Sensor angles relative to the heading (rad)."""
        return tuple(math.radians(a) for a in self.sensor_angles_deg)

    def lane_centre(self, lane: int) -> float:
        """y of the centre of `lane` (m)."""
        return (lane + 0.5) * self.lane_width

    def to_dict(self) -> dict[str, object]:
        """Plain dict of every field (tuples become lists), for TOML and file metadata."""
        out: dict[str, object] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


_STATIC_FIELDS = tuple(f.name for f in fields(SimParams) if f.name not in DATA_FIELDS)


def _flatten(params: SimParams) -> tuple[tuple[Any, ...], tuple[Any, ...]]:
    return tuple(getattr(params, n) for n in DATA_FIELDS), tuple(getattr(params, n) for n in _STATIC_FIELDS)


def _unflatten(static: tuple[Any, ...], data: tuple[Any, ...]) -> SimParams:
    # Not through __init__: inside a trace the data fields are tracers, which __post_init__ cannot
    # check (they were checked when the concrete instance was made).
    params = object.__new__(SimParams)
    for name, value in (*zip(_STATIC_FIELDS, static, strict=True), *zip(DATA_FIELDS, data, strict=True)):
        object.__setattr__(params, name, value)
    return params


jax.tree_util.register_pytree_node(SimParams, _flatten, _unflatten)
