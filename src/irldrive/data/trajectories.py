"""Trajectories: demonstrations (or any rollouts) as flat numpy arrays, and their `.npz` file.

Layout: every visited state of every episode, one row each, episode after episode. Episode e has
`episode_lengths[e]` = L steps and L + 1 states s_0 .. s_L, which occupy rows
`episode_starts[e]` .. `episode_starts[e] + L`. Row i holds the state and the action taken in it;
the last state of an episode takes no action and holds -1. This flat layout stores episodes of any
length without padding and lets a recorder append an episode by concatenation.

The file is an `.npz` (numpy's zip of `.npy` arrays; compressed, written atomically) with one array
per field below and `metadata`, a 0-d unicode array holding JSON:
`{"format": "irldrive.trajectories", "schema_version": 1, "params": {...SimParams...},
"source": ..., "seed": ...}`. Loading checks everything and refuses a bad file with one line naming
the file and the problem.

Minari (Farama's offline-RL dataset standard) is not offered as an export: it stores HDF5 or Arrow
(h5py or pyarrow as dependencies), wants a registered environment spec to rebuild the environment,
and every step's reward, which demonstrations for inverse RL do not have (the reward is what IRL
learns). The mapping is direct should it be wanted: observations = one-hot bins, actions, and
terminations = the collision flags.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from irldrive.config import from_dict
from irldrive.errors import UserError
from irldrive.io import atomic_save_npz
from irldrive.sim.params import SimParams

SCHEMA_VERSION = 1
"""Version of the file layout this module writes and reads."""

FORMAT_NAME = "irldrive.trajectories"

NO_ACTION = -1
"""The action stored for the last state of an episode, in which no action is taken."""

Source = str | Mapping[str, Any]
"""Where the episodes came from: "person" for driving by hand, or a JSON-able mapping such as
{"expert": "scripted", "style": {...}}."""


@dataclass(frozen=True, eq=False)
class Trajectories:
    """E episodes, N = sum(episode_lengths + 1) states in all, in the flat layout of the module
    docstring. Arrays are copied, made read-only and checked on construction (ValueError)."""

    bins: np.ndarray
    """(N, n_sensors) int32: the distance bin of each sensor; phi is their one-hot (see `features`)."""
    distances: np.ndarray
    """(N, n_sensors) float32: sensor readings (m)."""
    ego: np.ndarray
    """(N, 3) float32: x, y, heading of the agent (m, m, rad)."""
    cars: np.ndarray
    """(N, max_cars, 5) float32: x, y, heading, length, width of each car slot (m, m, rad, m, m)."""
    car_active: np.ndarray
    """(N, max_cars) bool: which car slots hold a car."""
    lane: np.ndarray
    """(N,) int32: the agent's lane (0 = rightmost)."""
    lateral_offset: np.ndarray
    """(N,) float32: y minus the centre of that lane (m, positive = left)."""
    actions: np.ndarray
    """(N,) int32: action taken in the state (0 straight, 1 left, 2 right); -1 in an episode's last state."""
    collision: np.ndarray
    """(N,) bool: the state is a collision; only an episode's last state can be one."""
    episode_lengths: np.ndarray
    """(E,) int32: steps of each episode, in [1, params.max_steps]."""
    params: SimParams
    """The simulator the episodes were driven in."""
    source: Source
    """"person", or a mapping describing the policy (e.g. the scripted expert and its style)."""
    seed: int | None
    """Seed of the episodes' roads and traffic (None if unknown)."""

    schema_version: ClassVar[int] = SCHEMA_VERSION

    _ARRAYS: ClassVar[tuple[str, ...]] = (
        "bins",
        "distances",
        "ego",
        "cars",
        "car_active",
        "lane",
        "lateral_offset",
        "actions",
        "collision",
        "episode_lengths",
    )

    def __post_init__(self) -> None:
        for name, dtype in _dtypes().items():
            value = getattr(self, name)
            if not isinstance(value, np.ndarray):
                raise ValueError(f"array {name!r} must be a numpy array, got {type(value).__name__}")
            if value.dtype != dtype:
                raise ValueError(f"array {name!r} has dtype {value.dtype}, expected {np.dtype(dtype)}")
            copy = np.array(value, copy=True)
            copy.setflags(write=False)
            object.__setattr__(self, name, copy)
        if not isinstance(self.params, SimParams):
            raise ValueError(f"params must be a SimParams, got {type(self.params).__name__}")
        _check_source(self.source)
        if isinstance(self.source, Mapping):
            object.__setattr__(self, "source", _plain(self.source))
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, int)):
            raise ValueError(f"seed must be an integer or None, got {self.seed!r}")
        _check_arrays(self)

    # Derived bookkeeping.

    @property
    def n_episodes(self) -> int:
        """E."""
        return int(self.episode_lengths.shape[0])

    @property
    def n_states(self) -> int:
        """N: rows, the states of all episodes."""
        return int(self.bins.shape[0])

    @property
    def n_steps(self) -> int:
        """Transitions (actions taken) of all episodes: N - E."""
        return int(self.episode_lengths.sum())

    @property
    def episode_starts(self) -> np.ndarray:
        """(E,) int64: row of each episode's first state s_0."""
        sizes = self.episode_lengths.astype(np.int64) + 1
        return np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)

    @property
    def episode_index(self) -> np.ndarray:
        """(N,) int64: the episode of each row."""
        return np.repeat(np.arange(self.n_episodes), self.episode_lengths.astype(np.int64) + 1)

    @property
    def step_index(self) -> np.ndarray:
        """(N,) int64: t of each row within its episode (0 for s_0)."""
        return np.arange(self.n_states) - np.repeat(
            self.episode_starts, self.episode_lengths.astype(np.int64) + 1
        )

    @property
    def episode_collision(self) -> np.ndarray:
        """(E,) bool: the episode ended in a collision."""
        last = self.episode_starts + self.episode_lengths.astype(np.int64)
        return self.collision[last]

    def episode(self, e: int) -> slice:
        """Rows of episode e (its states s_0 .. s_L)."""
        if not -self.n_episodes <= e < self.n_episodes:
            raise IndexError(f"episode {e} out of range for {self.n_episodes} episodes")
        e %= self.n_episodes
        start = int(self.episode_starts[e])
        return slice(start, start + int(self.episode_lengths[e]) + 1)

    def features(self) -> np.ndarray:
        """(N, n_features) float32 phi of every state: one-hot bins, sensor-major."""
        n_bins = self.params.n_bins
        phi = np.zeros((self.n_states, self.params.n_features), np.float32)
        idx = np.arange(self.params.n_sensors) * n_bins + self.bins
        np.put_along_axis(phi, idx.astype(np.int64), 1.0, axis=1)
        return phi

    def metadata(self) -> dict[str, Any]:
        """The JSON metadata written with the arrays."""
        return {
            "format": FORMAT_NAME,
            "schema_version": SCHEMA_VERSION,
            "params": self.params.to_dict(),
            "source": _plain(self.source),
            "seed": self.seed,
        }

    # Building.

    @classmethod
    def from_episode_batch(
        cls, batch: Any, params: SimParams, source: Source, seed: int | None
    ) -> Trajectories:
        """From an `irldrive.sim.rollout.EpisodeBatch` (padded (E, T+1) arrays with a valid mask)."""
        valid = np.asarray(batch.valid, bool)
        length = np.asarray(batch.length, np.int32)
        n_envs, t1 = valid.shape
        t = np.arange(t1)[None, :]
        actions = np.concatenate(
            [np.asarray(batch.actions, np.int32), np.full((n_envs, 1), NO_ACTION, np.int32)], axis=1
        )
        last = t == length[:, None]
        actions = np.where(last, NO_ACTION, actions).astype(np.int32)
        collision = last & np.asarray(batch.collision, bool)[:, None]

        def flat(a: Any, dtype: type) -> np.ndarray:
            return np.asarray(a)[valid].astype(dtype)

        return cls(
            bins=flat(batch.bins, np.int32),
            distances=flat(batch.distances, np.float32),
            ego=flat(batch.ego, np.float32),
            cars=flat(batch.cars, np.float32),
            car_active=flat(batch.car_active, np.bool_),
            lane=flat(batch.lane, np.int32),
            lateral_offset=flat(batch.lateral_offset, np.float32),
            actions=actions[valid],
            collision=collision[valid],
            episode_lengths=length,
            params=params,
            source=source,
            seed=seed,
        )

    @classmethod
    def concatenate(cls, parts: list[Trajectories]) -> Trajectories:
        """The episodes of all parts, in order; they must share params (source and seed of the first)."""
        if not parts:
            raise ValueError("concatenate needs at least one Trajectories")
        first = parts[0]
        for p in parts[1:]:
            if p.params != first.params:
                raise ValueError("cannot concatenate trajectories driven with different simulator parameters")
        arrays = {name: np.concatenate([getattr(p, name) for p in parts]) for name in cls._ARRAYS}
        return cls(**arrays, params=first.params, source=first.source, seed=first.seed)

    # The file.

    def save(self, path: Path | str) -> None:
        """Write the `.npz` file atomically (a temporary file, then a rename)."""
        arrays: dict[str, Any] = {name: getattr(self, name) for name in self._ARRAYS}
        arrays["metadata"] = np.array(json.dumps(self.metadata(), sort_keys=True))
        atomic_save_npz(Path(path), arrays)

    @classmethod
    def load(cls, path: Path | str, params: SimParams | None = None) -> Trajectories:
        """Read and check a file; UserError naming the file and the problem if anything is wrong.

        With `params`, also refuse a file whose features (sensors x bins) differ from theirs."""
        path = Path(path)
        arrays, meta = _read_npz(path)
        where = str(path)
        version = meta.get("schema_version")
        if meta.get("format") != FORMAT_NAME:
            raise UserError(
                f"{where}: not an irldrive trajectories file (metadata format {meta.get('format')!r})"
            )
        if version != SCHEMA_VERSION:
            raise UserError(
                f"{where}: unknown schema version {version!r} (this irldrive reads version {SCHEMA_VERSION})"
            )
        for key in ("params", "source", "seed"):
            if key not in meta:
                raise UserError(f"{where}: metadata lacks {key!r}")
        if not isinstance(meta["params"], dict):
            raise UserError(f"{where}: metadata 'params' must be a table of simulator parameters")
        try:
            file_params = from_dict(SimParams, meta["params"], where="params")
        except UserError as e:
            raise UserError(f"{where}: bad simulator parameters in the metadata ({e})") from None
        if params is not None and (params.n_sensors, params.n_bins) != (
            file_params.n_sensors,
            file_params.n_bins,
        ):
            raise UserError(
                f"{where}: wrong feature count: the file has {file_params.n_sensors} sensors x "
                f"{file_params.n_bins} bins = {file_params.n_features} features, expected "
                f"{params.n_sensors} x {params.n_bins} = {params.n_features}"
            )
        missing = [name for name in cls._ARRAYS if name not in arrays]
        if missing:
            raise UserError(f"{where}: missing array {missing[0]!r} (expected {', '.join(cls._ARRAYS)})")
        extra = sorted(set(arrays) - set(cls._ARRAYS))
        if extra:
            raise UserError(f"{where}: unexpected array {extra[0]!r}")
        try:
            return cls(**arrays, params=file_params, source=meta["source"], seed=meta["seed"])
        except ValueError as e:
            raise UserError(f"{where}: {e}") from None


def _dtypes() -> dict[str, Any]:
    return {
        "bins": np.int32,
        "distances": np.float32,
        "ego": np.float32,
        "cars": np.float32,
        "car_active": np.bool_,
        "lane": np.int32,
        "lateral_offset": np.float32,
        "actions": np.int32,
        "collision": np.bool_,
        "episode_lengths": np.int32,
    }


def _check_arrays(tr: Trajectories) -> None:
    """ValueError naming the first array that breaks the layout."""
    p = tr.params
    lengths = tr.episode_lengths
    if lengths.ndim != 1 or lengths.shape[0] < 1:
        raise ValueError(f"array 'episode_lengths' has shape {lengths.shape}, expected (E,) with E >= 1")
    if lengths.min() < 1 or lengths.max() > p.max_steps:
        raise ValueError(
            f"array 'episode_lengths' must lie in [1, max_steps = {p.max_steps}], "
            f"got values in [{lengths.min()}, {lengths.max()}]"
        )
    n = int(lengths.astype(np.int64).sum() + lengths.shape[0])
    rows = {getattr(tr, name).shape[0] if getattr(tr, name).ndim else -1 for name in tr._ARRAYS[:-1]}
    if len(rows) == 1 and rows != {n}:
        raise ValueError(
            f"episode bookkeeping: episode_lengths add up to {n} states "
            f"(sum of lengths + 1 per episode) but the arrays hold {rows.pop()}"
        )
    shapes = {
        "bins": (n, p.n_sensors),
        "distances": (n, p.n_sensors),
        "ego": (n, 3),
        "cars": (n, p.max_cars, 5),
        "car_active": (n, p.max_cars),
        "lane": (n,),
        "lateral_offset": (n,),
        "actions": (n,),
        "collision": (n,),
    }
    for name, shape in shapes.items():
        got = getattr(tr, name).shape
        if got != shape:
            if name == "bins" and len(got) == 2 and got[0] == n:
                raise ValueError(
                    f"wrong feature count: array 'bins' has {got[1]} sensors, the simulator parameters "
                    f"{p.n_sensors}"
                )
            raise ValueError(
                f"array {name!r} has shape {got}, expected {shape} "
                f"(N = {n} states of {lengths.shape[0]} episodes by episode_lengths)"
            )
    for name in ("distances", "ego", "cars", "lateral_offset"):
        a = getattr(tr, name)
        if not np.all(np.isfinite(a)):
            bad = int(np.argwhere(~np.isfinite(a))[0][0])
            raise ValueError(f"array {name!r} holds NaN or infinite values (first in row {bad})")
    if tr.bins.size and (tr.bins.min() < 0 or tr.bins.max() >= p.n_bins):
        raise ValueError(
            f"wrong feature count: array 'bins' holds bins in [{tr.bins.min()}, {tr.bins.max()}], "
            f"expected [0, n_bins = {p.n_bins})"
        )
    if tr.distances.size and (tr.distances.min() < 0 or tr.distances.max() > p.sensor_range + 1e-3):
        raise ValueError(f"array 'distances' must lie in [0, sensor_range = {p.sensor_range}] m")
    if tr.lane.min() < 0 or tr.lane.max() >= p.n_lanes:
        raise ValueError(f"array 'lane' must lie in [0, n_lanes = {p.n_lanes})")
    last = np.zeros(n, bool)
    last[np.cumsum(lengths.astype(np.int64) + 1) - 1] = True
    if np.any(tr.actions[last] != NO_ACTION):
        raise ValueError(f"array 'actions' must hold {NO_ACTION} in the last state of each episode")
    acting = tr.actions[~last]
    if acting.size and (acting.min() < 0 or acting.max() > 2):
        raise ValueError("array 'actions' must hold 0, 1 or 2 in every state but an episode's last")
    if np.any(tr.collision[~last]):
        raise ValueError("array 'collision' is set in a state that is not the last of its episode")


def _check_source(source: object) -> None:
    if isinstance(source, str):
        if not source:
            raise ValueError("source must not be empty")
        return
    if not isinstance(source, Mapping):
        raise ValueError(f"source must be a string or a mapping, got {type(source).__name__}")
    try:
        json.dumps(_plain(source))
    except (TypeError, ValueError) as e:
        raise ValueError(f"source must be JSON-serialisable ({e})") from None


def _plain(value: Any) -> Any:
    """Mappings to dicts and tuples to lists, recursively, so JSON round trips compare equal."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"non-finite number {value!r}")
    return value


_ZIP_MAGIC = b"PK\x03\x04"


def _read_npz(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The arrays and the parsed metadata of an `.npz`, or a UserError saying what is wrong."""
    where = str(path)
    if not path.exists():
        raise UserError(f"{where}: no such file")
    if path.is_dir():
        raise UserError(f"{where}: is a folder, expected an .npz file")
    size = path.stat().st_size
    if size == 0:
        raise UserError(f"{where}: empty file")
    with path.open("rb") as fh:
        head = fh.read(4)
    if not zipfile.is_zipfile(path):
        if head == _ZIP_MAGIC:
            raise UserError(f"{where}: truncated or corrupt .npz file (the zip directory is missing)")
        raise UserError(f"{where}: not an .npz file")
    arrays: dict[str, np.ndarray] = {}
    try:
        with np.load(path, allow_pickle=False) as npz:
            for key in npz.files:
                arrays[key] = npz[key]
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as e:
        raise UserError(f"{where}: truncated or corrupt .npz file ({e})") from None
    if "metadata" not in arrays:
        raise UserError(f"{where}: missing array 'metadata' (not written by irldrive?)")
    raw = arrays.pop("metadata")
    if raw.shape != () or raw.dtype.kind != "U":
        raise UserError(f"{where}: 'metadata' must be a single JSON string, got {raw.dtype} {raw.shape}")
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as e:
        raise UserError(f"{where}: 'metadata' is not valid JSON ({e})") from None
    if not isinstance(meta, dict):
        raise UserError(f"{where}: 'metadata' must be a JSON object")
    return arrays, meta
