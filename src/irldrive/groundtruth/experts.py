"""Optimal experts for a known reward: a DQN trained on r* with a large budget, cached on disk.

The expert of a ground-truth benchmark is the best policy our learner finds for w* itself: the DQN of
configs/dqn/expert.toml (`expert_dqn`; the benchmark's `[expert]`) given far more experience than the
IRL step. One session's greedy network varies a lot with its seed, so the expert is chosen among
independent sessions (docs/benchmark_irl.md):

    seed k = 0 .. seeds-1    one session of `dqn_config` with seed dqn_config.seed + k
    after each               its greedy network's true return on `validation_episodes` seeded
                             scenarios (seed `validation_seed`, apart from any evaluation seed)

and the expert is the session with the best validation return (model selection on validation
scenarios, never on the held-out ones the score uses). For a linear reward the DQN trains on the
unit vector w* / ||w*||, as the IRL loop's RL step does, so the expert depends on the reward's
direction only; a nonlinear reward is trained on as it is.

Cache layout, `cache_dir/expert-<hash of (the reward, params, configs)>/`:

    q_network.npz    the chosen network (written last: its presence means the expert is complete)
    expert.json      the reward, the configs, each session's validation return and collision rate
    seed-NN/         each session's run (metrics.jsonl, q_network.npz, validation.json); a session
                     killed part-way keeps its checkpoint and resumes on the next call
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from irldrive.config import preset, to_dict
from irldrive.errors import UserError
from irldrive.eval.evaluation import evaluate
from irldrive.io import atomic_write_bytes, atomic_write_text
from irldrive.irl.core import unit_reward
from irldrive.rewards import LinearReward, StateReward, as_reward, reward_fingerprint, reward_vector
from irldrive.rl.checkpoint import load_q_network
from irldrive.rl.config import DQNConfig
from irldrive.rl.network import QNetwork
from irldrive.rl.session import train
from irldrive.runfiles import CHECKPOINT_DIR, CHECKPOINT_FILE, Q_NETWORK_FILE
from irldrive.sim.params import SimParams

CACHE_VERSION = 3
"""Bumped when what an expert is (its training procedure) changes, so old cache entries are not reused."""

VALIDATION_FILE = "validation.json"


@dataclass(frozen=True)
class ExpertSelection:
    """How many sessions are trained and how the best of them is chosen."""

    seeds: int = 3
    """Independent sessions (seeds dqn_config.seed, +1, ...); 1 takes the only one."""
    validation_episodes: int = 200
    """Seeded scenarios each session's greedy network is rated on."""
    validation_seed: int = 7_000_001
    """Their seed; keep it apart from the evaluation's held-out seeds."""

    def __post_init__(self) -> None:
        for name in ("seeds", "validation_episodes"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"ExpertSelection.{name} must be an integer >= 1, got {value!r}")


def expert_dqn() -> DQNConfig:
    """The expert's DQN preset (configs/dqn/expert.toml): one session per seed of the selection."""
    return preset(DQNConfig, "dqn/expert", "dqn")


EXPERT_SELECTION = ExpertSelection()


def training_reward(reward: StateReward | np.ndarray, params: SimParams) -> StateReward:
    """What the expert trains on: a linear reward's unit direction, any other reward as it is.
    UserError for a linear reward that weighs nothing."""
    r = as_reward(reward, params, source="reward weights")
    if isinstance(r, LinearReward):
        w = np.asarray(r.weights, np.float64)
        if not np.any(w):
            raise UserError("reward weights: all zero; an expert needs a reward that prefers something")
        return LinearReward(weights=jnp.asarray(unit_reward(w)), n_bins=r.n_bins)
    return r


def expert_key(
    reward: StateReward | np.ndarray,
    params: SimParams,
    config: DQNConfig,
    selection: ExpertSelection = EXPERT_SELECTION,
) -> str:
    """16 hex digits of the SHA-256 of (the training reward: a linear one's float32 bytes, another's
    fingerprint; params, configs, CACHE_VERSION)."""
    r = training_reward(reward, params)
    what = (
        np.ascontiguousarray(reward_vector(r), dtype="<f4").tobytes().hex()
        if isinstance(r, LinearReward)
        else {"fingerprint": reward_fingerprint(r), "kind": type(r).__name__}
    )
    payload = json.dumps(
        {
            "version": CACHE_VERSION,
            "weights": what,
            "sim": params.to_dict(),
            "dqn": to_dict(config),
            "selection": dataclasses.asdict(selection),
        },
        sort_keys=True,
    )
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def expert_dir(
    cache_dir: Path | str,
    reward: StateReward | np.ndarray,
    params: SimParams,
    config: DQNConfig,
    selection: ExpertSelection = EXPERT_SELECTION,
) -> Path:
    """The cache folder of the expert for (reward, params, configs)."""
    return Path(cache_dir) / f"expert-{expert_key(reward, params, config, selection)}"


def optimal_expert(
    reward: StateReward | np.ndarray,
    params: SimParams,
    dqn_config: DQNConfig,
    cache_dir: Path | str = Path("runs") / "experts",
    *,
    selection: ExpertSelection = EXPERT_SELECTION,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> QNetwork:
    """The DQN expert for the reward r* (a StateReward, or (n_features,) weights w*): loaded from the
    cache, or trained (resuming a killed session) and cached. See the module docstring for the
    procedure and files."""
    say = log if log is not None else (lambda _msg: None)
    truth = as_reward(reward, params, source="reward weights")
    unit = training_reward(truth, params)
    folder = expert_dir(cache_dir, truth, params, dqn_config, selection)
    net_file = folder / Q_NETWORK_FILE
    if net_file.exists():
        q, saved_config, saved_params = load_q_network(net_file)
        # The folder's name keys every config; the file's own record (the chosen session's config,
        # whose seed may differ) must at least describe this network and simulator.
        if saved_config.hidden != dqn_config.hidden or saved_params != params:
            raise UserError(f"{net_file}: cached for other configs than asked for; delete {folder}")
        say(f"expert: cached in {folder}")
        return q

    records: list[dict[str, float]] = []
    for k in range(selection.seeds):
        sdir = folder / f"seed-{k:02d}"
        if (sdir / VALIDATION_FILE).exists():  # finished by an earlier call
            records.append(json.loads((sdir / VALIDATION_FILE).read_text()))
            continue
        config = dataclasses.replace(dqn_config, seed=dqn_config.seed + k)
        t0 = time.perf_counter()
        if (sdir / Q_NETWORK_FILE).exists():  # trained, killed before its rating was written
            q = load_q_network(sdir / Q_NETWORK_FILE)[0]
        else:
            resume = (sdir / CHECKPOINT_DIR / CHECKPOINT_FILE).exists()
            if not resume and sdir.exists():
                shutil.rmtree(sdir)  # killed before its first checkpoint: nothing worth keeping
            say(
                f"expert: session {k + 1}/{selection.seeds} (seed {config.seed}), "
                f"{'resuming ' if resume else ''}{config.total_steps:,} env steps"
            )
            q = train(config, unit, params, out_dir=sdir, resume=resume, progress=progress).q_network
        ev = evaluate(
            q,
            params,
            episodes=selection.validation_episodes,
            seed=selection.validation_seed,
            gamma=config.gamma,
        )
        record = {
            "return": float(ev.returns(truth).mean()),
            "collision_rate": ev.collision_rate,
            "seconds": time.perf_counter() - t0,
        }
        atomic_write_text(sdir / VALIDATION_FILE, json.dumps(record) + "\n")
        # The replay makes the checkpoint large; the finished network is all that is needed now.
        shutil.rmtree(sdir / CHECKPOINT_DIR, ignore_errors=True)
        records.append(record)
        say(
            f"expert: session {k + 1}: validation return {record['return']:.2f}, collisions {ev.collision_rate:.1%}"
        )

    best = int(np.argmax([r["return"] for r in records]))
    _write_summary(folder, truth, unit, dqn_config, selection, params, records, best)
    # The chosen network, copied byte for byte; written last, it marks the expert complete.
    atomic_write_bytes(net_file, (folder / f"seed-{best:02d}" / Q_NETWORK_FILE).read_bytes())
    say(f"expert: session {best + 1} chosen (validation return {records[best]['return']:.2f}), in {folder}")
    return load_q_network(net_file)[0]


def _write_summary(
    folder: Path,
    truth: StateReward,
    unit: StateReward,
    config: DQNConfig,
    selection: ExpertSelection,
    params: SimParams,
    records: list[dict[str, float]],
    best: int,
) -> None:
    summary: dict[str, Any] = {
        "cache_version": CACHE_VERSION,
        "reward": type(truth).__name__,
        "weights": [float(v) for v in reward_vector(truth)],
        "unit_weights": [float(v) for v in reward_vector(unit)],
        "dqn": to_dict(config),
        "selection": dataclasses.asdict(selection),
        "sim": params.to_dict(),
        "validation_returns": [r["return"] for r in records],
        "validation_collision_rates": [r["collision_rate"] for r in records],
        "session_seconds": [r["seconds"] for r in records],
        "chosen_seed": config.seed + best,
        "chosen_session": best,
    }
    atomic_write_text(folder / "expert.json", json.dumps(summary, indent=1) + "\n")
