"""A plain-Python twin of one road's step, for the single Gymnasium env.

Why: a jitted JAX step of one road costs 100-200 us on CPU (tens of tiny XLA kernels, each with a fixed
launch cost, plus the transfer back), which caps `HighwayEnv.step` at a few thousand steps per second.
The same arithmetic on Python floats takes a few tens of microseconds. The randomness still comes from
JAX: the rows of uniforms of the envs' key scheme (`irldrive.envs.kernels`), many rows per call, so
the twin follows the JAX simulator step for step; tests/test_envs.py checks that it does (readings within
1e-4 m, identical bins, collisions and respawns) over many random episodes.

The twin mirrors `irldrive.sim.core.step_from_uniforms` / `reset_from_uniforms` line by line (the
same order: the agent moves, the cars move, collisions, respawns, sensors), in float64. Change both
together.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from irldrive.envs.kernels import draw_rows, seed_key_data
from irldrive.sim.dynamics import motion_table
from irldrive.sim.params import SimParams
from irldrive.sim.state import SimState
from irldrive.sim.traffic import DRAWS_PER_CAR

FIRST_BLOCK, BLOCK = 64, 1024
"""Rows of uniforms drawn per JAX call: a few after a seed (evaluation reseeds every episode), many
afterwards (a call costs a few hundred microseconds whatever its size, a row a fraction of one)."""

_TINY = 1e-12
_F32 = array("f", [0.0])


def f32(x: float) -> float:
    """x rounded to float32 (storing into an array of C floats rounds; much cheaper than numpy)."""
    _F32[0] = x
    return _F32[0]


@dataclass
class TwinState:
    """One road, as Python numbers (the fields of SimState)."""

    ego_x: float
    ego_y: float
    ego_heading: float
    car_x: list[float]
    car_lane: list[int]
    car_speed: list[float]
    car_active: list[bool]
    t: int

    def to_sim_state(self) -> SimState:
        """The same road as a SimState (float32 / int32 / bool JAX arrays)."""
        return SimState(
            ego_x=jnp.float32(self.ego_x),
            ego_y=jnp.float32(self.ego_y),
            ego_heading=jnp.float32(self.ego_heading),
            car_x=jnp.asarray(self.car_x, jnp.float32),
            car_lane=jnp.asarray(self.car_lane, jnp.int32),
            car_speed=jnp.asarray(self.car_speed, jnp.float32),
            car_active=jnp.asarray(self.car_active, jnp.bool_),
            t=jnp.int32(self.t),
        )


# ---------------------------------------------------------------------- randomness, from JAX


class RowStream:
    """An env's rows of uniforms (see `irldrive.envs.kernels`), fetched from JAX BLOCK rows at a time."""

    def __init__(self, params: SimParams) -> None:
        self.params = params
        self._key: np.ndarray | None = None
        self._start = 0
        self._rows: list[list[float]] = []

    def seed(self, seed: int) -> None:
        """Use the key of `seed` from now on."""
        self._key = seed_key_data(seed)
        self._rows = []

    def row(self, n: int) -> list[float]:
        """Row n: step_draws + reset_draws uniforms, as Python floats."""
        if self._key is None:
            raise RuntimeError("RowStream.row before seed()")
        if not self._start <= n < self._start + len(self._rows):
            count = FIRST_BLOCK if not self._rows else BLOCK
            block = draw_rows(self._key, np.int32(n), count, self.params)
            self._start, self._rows = n, np.asarray(block, np.float64).tolist()
        return self._rows[n - self._start]


# ---------------------------------------------------------------------- the road


class Twin:
    """reset / step / sensors of one road on Python floats (see the module docstring)."""

    def __init__(self, params: SimParams) -> None:
        p = self.params = params
        self.half_l, self.half_w = p.car_length / 2, p.car_width / 2
        self.motion = motion_table(p)
        self.rays = [(math.cos(a), math.sin(a)) for a in p.sensor_angles]
        self.edges = np.asarray([b * p.bin_width for b in range(1, p.n_bins)], np.float32)
        self.respawn_min = p.respawn_min_fraction * p.env_length
        self.speed_range = f32(p.car_speed_max - p.car_speed_min)
        self.dt = f32(p.dt)
        self.turns = [f32(row[0]) for row in self.motion]

    def lane_y(self, lane: int) -> float:
        return (lane + 0.5) * self.params.lane_width

    def _place(
        self,
        u: list[float],
        state: TwinState,
        replace: list[bool],
        ahead_min: float,
        ahead_max: float,
    ) -> None:
        """`place_cars_from_uniforms`, in place."""
        p = self.params
        for i in range(p.max_cars):
            if not replace[i]:
                continue
            row = u[i * DRAWS_PER_CAR : (i + 1) * DRAWS_PER_CAR]
            occupied = {state.car_lane[j] for j in range(p.max_cars) if j != i and state.car_active[j]}
            free = [lane for lane in range(p.n_lanes) if lane not in occupied]
            state.car_lane[i] = free[min(math.floor(row[0] * len(free)), len(free) - 1)]
            # float32 as XLA computes it (see `step`): a * b + c is one fused multiply-add.
            near = f32(state.ego_x + f32(ahead_min))
            state.car_x[i] = f32(near + row[1] * f32(ahead_max - ahead_min))
            state.car_speed[i] = f32(f32(p.car_speed_min) + row[2] * self.speed_range)
            state.car_active[i] = row[3] < p.spawn_probability

    def reset(self, u: list[float]) -> TwinState:
        """`reset_from_uniforms`: u has reset_draws(params) uniforms."""
        p = self.params
        lane = p.start_lane if p.start_lane >= 0 else min(math.floor(u[0] * p.n_lanes), p.n_lanes - 1)
        n = p.max_cars
        state = TwinState(0.0, self.lane_y(lane), 0.0, [0.0] * n, [0] * n, [0.0] * n, [False] * n, 0)
        self._place(u[1:], state, [True] * n, p.initial_min_ahead, p.env_length)
        return state

    def collided(self, s: TwinState) -> bool:
        """`irldrive.sim.core.collided`: walls, then the separating-axis test against each car."""
        hl, hw = self.half_l, self.half_w
        c, sn = math.cos(s.ego_heading), math.sin(s.ego_heading)
        ac, asn = abs(c), abs(sn)
        extent = hl * asn + hw * ac
        if s.ego_y - extent <= 0.0 or s.ego_y + extent >= self.params.road_width:
            return True
        r_x, r_y = hl * ac + hw * asn, hl * asn + hw * ac
        for i in range(self.params.max_cars):
            if not s.car_active[i]:
                continue
            ddx, ddy = s.car_x[i] - s.ego_x, self.lane_y(s.car_lane[i]) - s.ego_y
            if abs(ddx) > r_x + hl or abs(ddy) > r_y + hw:
                continue
            # The box's half extents along the rotated axes equal r_x and r_y (both boxes are the same size).
            if abs(ddx * c + ddy * sn) > hl + r_x or abs(-ddx * sn + ddy * c) > hw + r_y:
                continue
            return True
        return False

    def sensors(self, s: TwinState) -> list[float]:
        """`irldrive.sim.sensors.sensor_distances`: the slab method per ray and car, in float64.

        Written with branches instead of min/max calls (a Python call costs more than the arithmetic):
        the slab entry and exit are ordered by the sign of the direction, and a box whose exit lies
        behind the ray or whose entry lies beyond the nearest reading so far is skipped. Both give the
        slab method's answer.
        """
        p = self.params
        r, width = p.sensor_range, p.road_width
        ox, oy = s.ego_x, s.ego_y
        ch, sh = math.cos(s.ego_heading), math.sin(s.ego_heading)
        hl, hw = self.half_l, self.half_w
        boxes = [
            (s.car_x[i] - hl - ox, s.car_x[i] + hl - ox, self.lane_y(s.car_lane[i]) - hw - oy, 2 * hw)
            for i in range(p.max_cars)
            if s.car_active[i]
        ]
        out = []
        for ca, sa in self.rays:
            dx, dy = ch * ca - sh * sa, sh * ca + ch * sa
            if dy < -_TINY:
                best = -oy / dy
            elif dy > _TINY:
                best = (width - oy) / dy
            else:
                best = r
            if best > r:
                best = r
            elif best < 0.0:
                best = 0.0
            if boxes:
                # As in the JAX slab method: a direction component under _TINY counts as +_TINY.
                inv_dx = 1.0 / dx if abs(dx) >= _TINY else 1.0 / _TINY
                inv_dy = 1.0 / dy if abs(dy) >= _TINY else 1.0 / _TINY
                for x_lo, x_hi, y_lo, height in boxes:
                    if inv_dx > 0:
                        tx_near, tx_far = x_lo * inv_dx, x_hi * inv_dx
                    else:
                        tx_near, tx_far = x_hi * inv_dx, x_lo * inv_dx
                    if tx_far < 0.0 or tx_near > best:
                        continue
                    y_hi = y_lo + height
                    if inv_dy > 0:
                        ty_near, ty_far = y_lo * inv_dy, y_hi * inv_dy
                    else:
                        ty_near, ty_far = y_hi * inv_dy, y_lo * inv_dy
                    if ty_far < 0.0 or ty_near > best:
                        continue
                    t_near = tx_near if tx_near > ty_near else ty_near
                    t_far = tx_far if tx_far < ty_far else ty_far
                    if t_far >= t_near:  # the slabs overlap ahead of the origin (both exits >= 0)
                        best = t_near if t_near > 0.0 else 0.0
            out.append(best)
        return out

    def step(self, u: list[float], s: TwinState, action: int) -> tuple[TwinState, list[float], bool, bool]:
        """`step_from_uniforms`, in place: (state reached, readings, terminated, truncated)."""
        p = self.params
        _, chord, cos_g, sin_g = self.motion[action]
        ch, sh = math.cos(s.ego_heading), math.sin(s.ego_heading)
        # The state is kept in float32 like the JAX state, each update rounded where XLA rounds it:
        # a sum once (float32 + float32 is exact in float64), a * b + c once too (XLA fuses it into
        # a multiply-add; a float32 product is exact in float64). Then the two states stay equal to
        # the last bit nearly always, instead of drifting apart by the millimetres that 300 float32
        # additions accumulate.
        s.ego_x = f32(s.ego_x + chord * (ch * cos_g - sh * sin_g))
        s.ego_y = f32(s.ego_y + chord * (sh * cos_g + ch * sin_g))
        s.ego_heading = f32(s.ego_heading + self.turns[action])
        for i in range(p.max_cars):
            s.car_x[i] = f32(s.car_x[i] + s.car_speed[i] * self.dt)
            if p.passed_cars_leave and f32(s.car_x[i] + self.half_l) < s.ego_x:  # `traffic.passed`
                s.car_active[i] = False
        s.t += 1
        terminated = self.collided(s)
        behind = [x < s.ego_x - p.respawn_behind for x in s.car_x]
        if any(behind):
            self._place(u, s, behind, self.respawn_min, p.env_length)
        truncated = s.t >= p.max_steps and not terminated
        return s, self.sensors(s), terminated, truncated
