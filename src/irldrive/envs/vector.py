"""HighwayVectorEnv: many roads stepped by one jitted call, behind Gymnasium's VectorEnv API (1.x).

Importing it under Gymnasium 0.29 raises an ImportError naming the version it needs
(`registration.vector_api_error`); the single-road `HighwayEnv` works there.

Autoreset mode: SAME_STEP (`metadata["autoreset_mode"]`). A road whose episode ends in a step is reset
inside that same jitted step (`irldrive.sim.step_autoreset`): the returned observation and the top-level
info describe the fresh road, while `terminated`, `truncated` and `reward` belong to the transition
that ended the episode. The state reached, as Gymnasium's SyncVectorEnv does it in this mode, is in
`info["final_obs"]` (an object array holding the (n_features,) final observation of each ended road,
None elsewhere; mask `info["_final_obs"]`) and `info["final_info"]` (the info arrays of the states
reached, for every road, with the mask `info["final_info"]["_<key>"]` and `info["_final_info"]` of the
ended roads).

Info, batched over the roads (n = num_envs): `sensor_distances` (n, n_sensors), `ego` (n, 3), `cars`
(n, max_cars, 5) with `car_active` (n, max_cars) telling which rows hold a car (a batch cannot hold a
ragged list of active cars), `lane` (n,), `lateral_offset` (n,), `collision` (n,), each with its `_key`
mask. Seeding: `reset(seed=s)` seeds road i with s + i, and road i then drives exactly as
`HighwayEnv` reset with seed s + i and given the same actions, over any number of episodes (see
`irldrive.envs.kernels` for the key scheme).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import jax
import numpy as np
import numpy.typing as npt
from gymnasium.vector.utils import batch_space

from irldrive.envs import kernels
from irldrive.envs.highway import resolve_weights
from irldrive.envs.registration import vector_api_error

try:
    from gymnasium.vector import AutoresetMode, VectorEnv
except ImportError:  # gymnasium 0.29: no AutoresetMode
    raise vector_api_error() from None
from irldrive.sim.params import SimParams
from irldrive.sim.state import SimState


def batched_info(view: kernels.HostView, collision: np.ndarray) -> dict[str, Any]:
    """The info arrays of a batched HostView (numpy), each with its all-True `_key` mask."""
    info: dict[str, Any] = {
        "sensor_distances": view.distances,
        "ego": view.ego,
        "cars": view.cars,
        "car_active": view.car_active,
        "lane": view.lane,
        "lateral_offset": view.lateral_offset,
        "collision": collision,
    }
    every = np.ones(collision.shape[0], bool)
    for key in list(info):
        info[f"_{key}"] = every
    return info


class HighwayVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """num_envs roads of `HighwayEnv`, stepped together in one jitted call (see the module docstring)."""

    # Gymnasium declares metadata as an instance attribute (a type checker refuses a ClassVar here).
    metadata: dict[str, Any] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        num_envs: int,
        params: SimParams | None = None,
        weights: npt.ArrayLike | None = None,
        render_mode: str | None = None,
    ) -> None:
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if render_mode is not None:
            raise ValueError("HighwayVectorEnv does not render; use HighwayEnv(render_mode=...)")
        self.num_envs = num_envs
        self.params = params if params is not None else SimParams()
        self.render_mode = None
        self.weights = resolve_weights(weights, self.params)
        self._weights_dev = jax.device_put(self.weights)
        n = self.params.n_features
        self.single_observation_space = gym.spaces.Box(0.0, 1.0, (n,), np.float32)
        self.single_action_space = gym.spaces.Discrete(3)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._key_data: np.ndarray | None = None  # (num_envs, 2) uint32
        self._row = 0
        self._states: SimState | None = None  # on the device

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Fresh roads. seed: one int (road i gets seed + i) or one per road; None goes on from the
        current keys (or seeds them once from `np_random`)."""
        super().reset(seed=seed if isinstance(seed, int) else None)
        if seed is not None or self._key_data is None:
            if seed is None:
                seed = int(self.np_random.integers(0, 2**31 - 1))
            seeds = [seed + i for i in range(self.num_envs)] if isinstance(seed, int) else list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset needs {self.num_envs} seeds, got {len(seeds)}")
            self._key_data = np.stack([kernels.seed_key_data(int(s)) for s in seeds])
            self._row = 0
        else:
            self._row += 1
        self._states, view = kernels.batch_reset(
            self._key_data, np.int32(self._row), self._weights_dev, self.params
        )
        v = jax.device_get(view)
        return v.obs, batched_info(v, np.zeros(self.num_envs, bool))

    def step(
        self, actions: npt.ArrayLike
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step of every road; ended roads restart in the same step (SAME_STEP autoreset)."""
        if self._states is None or self._key_data is None:
            raise RuntimeError("HighwayVectorEnv.step called before reset()")
        a = np.asarray(actions)
        if a.shape != (self.num_envs,):
            raise ValueError(f"actions must have shape ({self.num_envs},), got {a.shape}")
        if np.any((a < 0) | (a > 2)) or not np.all(a == np.round(a)):
            raise ValueError("actions must be 0 (straight), 1 (left) or 2 (right)")
        self._row += 1
        self._states, view, final = kernels.batch_step(
            self._key_data,
            np.int32(self._row),
            self._states,
            a.astype(np.int32),
            self._weights_dev,
            self.params,
        )
        v, f = jax.device_get((view, final))
        terminated, truncated = f.terminated, f.truncated
        ended = terminated | truncated
        # The roads to act in next are fresh where an episode ended, so none of them is in a collision.
        info = batched_info(v, np.zeros(self.num_envs, bool))
        if np.any(ended):
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = f.obs[i]
            final_info = batched_info(f, terminated)
            for key in [k for k in final_info if not k.startswith("_")]:
                final_info[f"_{key}"] = ended
            info.update(final_obs=final_obs, _final_obs=ended, final_info=final_info, _final_info=ended)
        return v.obs, v.reward, terminated, truncated, info
