"""HighwayEnv: one road of the simulator behind Gymnasium's Env API.

Observation: the 208 binary features phi (float32 0/1). Actions: Discrete(3), 0 straight, 1 steer left,
2 steer right. Reward: w·phi(s') for the weights given at construction (default: the hand-made reward
of `irldrive.rewards.handmade_weights`). `info`, after reset and every step: `sensor_distances`
(n_sensors,) float32 (m), `ego` (3,) x, y, heading, `cars` (n, 5) x, y, heading, length, width of each
active car, `lane` int, `lateral_offset` float (m), `collision` bool.

Two backends compute the same steps from the same seeds (tests/test_envs.py checks it):
- "twin" (default): `irldrive.envs.twin`, the step in plain Python with the random numbers drawn by
  JAX along the key chain of the JAX kernels, a block of steps per call; tens of microseconds a step.
- "jax": one call of a jitted function per step (step, sensors, features, reward and info together;
  the PRNG key and the road state stay on the device) and one `jax.device_get` of its outputs. On CPU
  that is 100-300 us a step, mostly XLA's fixed cost per kernel, which is why the twin exists.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import gymnasium as gym
import jax
import numpy as np
import numpy.typing as npt

from irldrive.envs import kernels
from irldrive.envs.kernels import seed_key_data
from irldrive.envs.twin import RowStream, Twin, TwinState
from irldrive.sim.core import step_draws
from irldrive.sim.params import SimParams
from irldrive.sim.state import SimState

RENDER_MODES = ("human", "rgb_array")
BACKENDS = ("twin", "jax")


def resolve_weights(weights: npt.ArrayLike | None, params: SimParams) -> np.ndarray:
    """(n_features,) float32 reward weights: the given ones, or the hand-made reward if None."""
    if weights is None:
        from irldrive.rewards import handmade_weights

        weights = handmade_weights(params)
    w = np.asarray(weights, dtype=np.float32)
    if w.shape != (params.n_features,):
        raise ValueError(f"reward weights must have shape ({params.n_features},), got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("reward weights must be finite")
    return w


def host_info(view: kernels.HostView) -> dict[str, Any]:
    """The Gymnasium info dict of one road's HostView (numpy, after device_get)."""
    active = np.asarray(view.car_active, dtype=bool)
    return {
        "sensor_distances": np.asarray(view.distances, dtype=np.float32),
        "ego": np.asarray(view.ego, dtype=np.float32),
        "cars": np.asarray(view.cars, dtype=np.float32)[active],
        "lane": int(view.lane),
        "lateral_offset": float(view.lateral_offset),
        "collision": bool(view.terminated),
    }


class HighwayEnv(gym.Env[np.ndarray, np.int64]):
    """The highway of the paper as a Gymnasium environment (see the module docstring)."""

    # Gymnasium declares metadata as an instance attribute (a type checker refuses a ClassVar here).
    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 10}  # noqa: RUF012

    def __init__(
        self,
        params: SimParams | None = None,
        weights: npt.ArrayLike | None = None,
        render_mode: str | None = None,
        backend: Literal["twin", "jax"] = "twin",
    ) -> None:
        self.params = params if params is not None else SimParams()
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.params.dt)}
        self.weights = resolve_weights(weights, self.params)
        self._n_step = step_draws(self.params)
        self._weights_list = self.weights.tolist()
        self._weights_dev = jax.device_put(self.weights)
        n = self.params.n_features
        self.observation_space = gym.spaces.Box(0.0, 1.0, (n,), np.float32)
        self.action_space = gym.spaces.Discrete(3)
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.backend = backend
        self._key_data: np.ndarray | None = None  # the env's key (kernels.seed_key_data)
        self._row = 0  # index of the last row of randomness used
        self._ended_at_row = False  # the episode ended at step self._row: the next road is its reset part
        self._state: SimState | None = None  # jax backend: the road, on the device
        self._twin = Twin(self.params)
        self._stream = RowStream(self.params)
        self._twin_state: TwinState | None = None  # twin backend: the road
        self._feature_offsets = np.arange(self.params.n_sensors) * self.params.n_bins
        self._view: kernels.HostView | None = None  # host copy of the last observation and info
        self._t = 0
        self._viewer: Any = None

    # ------------------------------------------------------------------ API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """A fresh road. The same seed gives the same road and, under the same actions, the same
        episodes; without a seed the env's stream goes on (seeded once from `np_random`), and after an
        ended episode the road is the one the vector env would autoreset into (`kernels`)."""
        super().reset(seed=seed)
        if seed is not None or self._key_data is None:
            if seed is None:
                seed = int(self.np_random.integers(0, 2**31 - 1))
            self._key_data = seed_key_data(seed)
            self._stream.seed(seed)
            self._row = 0
        elif not self._ended_at_row:
            self._row += 1
        self._ended_at_row = False
        if self.backend == "twin":
            self._twin_state = self._twin.reset(self._stream.row(self._row)[self._n_step :])
            self._view, info = self._twin_view(self._twin.sensors(self._twin_state), False, False, reward=0.0)
        else:
            self._state, view = kernels.single_reset(
                self._key_data, np.int32(self._row), self._weights_dev, self.params
            )
            self._view = jax.device_get(view)
            info = host_info(self._view)
        self._t = 0
        if self.render_mode == "human":
            self.render()
        return np.asarray(self._view.obs), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One step of params.dt; the observation, reward and info describe the state reached."""
        if self._view is None:
            raise RuntimeError("HighwayEnv.step called before reset()")
        a = int(action)
        if not 0 <= a < 3:
            raise ValueError(f"action must be 0 (straight), 1 (left) or 2 (right), got {action!r}")
        self._row += 1
        if self._twin_state is not None:
            u = self._stream.row(self._row)
            _, readings, terminated, truncated = self._twin.step(u, self._twin_state, a)
            v, info = self._twin_view(readings, terminated, truncated)
            self._view = v
        else:
            assert self._key_data is not None and self._state is not None
            self._state, view = kernels.single_step(
                self._key_data, np.int32(self._row), self._state, np.int32(a), self._weights_dev, self.params
            )
            v = self._view = jax.device_get(view)
            terminated, truncated = bool(v.terminated), bool(v.truncated)
            info = host_info(v)
        self._t += 1
        self._ended_at_row = terminated or truncated
        if self.render_mode == "human":
            self.render(action=a)
        return np.asarray(v.obs), float(v.reward), terminated, truncated, info

    def render(self, action: int | None = None) -> np.ndarray | None:  # type: ignore[override]
        """Draw the current road: a frame (height, width, 3) uint8 in rgb_array mode, the window in
        human mode; None without a render mode."""
        if self.render_mode is None:
            gym.logger.warn("HighwayEnv.render() without a render_mode; pass render_mode at construction")
            return None
        if self._view is None:
            raise RuntimeError("HighwayEnv.render called before reset()")
        from irldrive.render.view import Scene
        from irldrive.render.viewer import Viewer

        if self._viewer is None:
            self._viewer = Viewer(self.params, mode=self.render_mode)  # type: ignore[arg-type]
        v = self._view
        scene = Scene(
            ego=np.asarray(v.ego, np.float64),
            cars=np.asarray(v.cars, np.float64).reshape(-1, 5),
            car_active=np.asarray(v.car_active, bool).reshape(-1),
            t=self._t,
            lane=int(v.lane),
            lateral_offset=float(v.lateral_offset),
        )
        frame: np.ndarray | None = self._viewer.draw(scene, v.distances, action=action)
        return frame

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    # ------------------------------------------------------------------ for tools

    @property
    def state(self) -> SimState:
        """The current road state (device arrays; read-only by convention)."""
        if self._twin_state is not None:
            return self._twin_state.to_sim_state()
        if self._state is None:
            raise RuntimeError("HighwayEnv.state read before reset()")
        return self._state

    def _twin_view(
        self, readings: list[float], terminated: bool, truncated: bool, reward: float | None = None
    ) -> tuple[kernels.HostView, dict[str, Any]]:
        """The HostView of the twin's current road (numpy, as the JAX kernels would return it) and its
        info dict, built straight from Python numbers (numpy calls on tiny arrays cost microseconds)."""
        s = self._twin_state
        assert s is not None
        p = self.params
        d = np.array(readings, np.float32)
        index = self._feature_offsets + np.searchsorted(self._twin.edges, d, side="right")
        obs = np.zeros(p.n_features, np.float32)
        obs[index] = 1.0
        if reward is None:
            w = self._weights_list
            reward = sum([w[i] for i in index.tolist()])
        lane = min(max(math.floor(s.ego_y / p.lane_width), 0), p.n_lanes - 1)
        offset = s.ego_y - (lane + 0.5) * p.lane_width
        rows = [
            [s.car_x[i], (s.car_lane[i] + 0.5) * p.lane_width, 0.0, p.car_length, p.car_width]
            for i in range(p.max_cars)
        ]
        ego = np.array((s.ego_x, s.ego_y, s.ego_heading), np.float32)
        view = kernels.HostView(
            obs=obs,
            reward=np.float32(reward),
            terminated=np.bool_(terminated),
            truncated=np.bool_(truncated),
            distances=d,
            ego=ego,
            cars=np.array(rows, np.float32).reshape(p.max_cars, 5),
            car_active=np.array(s.car_active, bool),
            lane=np.int32(lane),
            lateral_offset=np.float32(offset),
        )
        info = {
            "sensor_distances": d,
            "ego": ego,
            "cars": np.array([r for r, on in zip(rows, s.car_active, strict=True) if on], np.float32).reshape(
                -1, 5
            ),
            "lane": lane,
            "lateral_offset": float(np.float32(offset)),
            "collision": terminated,
        }
        return view, info
