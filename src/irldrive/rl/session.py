"""`train`: one DQN session on a reward r(s'), the Python side of the compiled chunks.

A *session* is `config.total_steps` env steps, rounded up to whole chunks of `config.chunk_steps`.
Python runs the compiled chunk (`irldrive.rl.dqn.chunk_function`) once per chunk and, between
chunks, updates the session's choice of its result (`irldrive.rl.selection`), streams the metrics,
advances the progress bar and writes the checkpoint. The reward (w·phi, or any
`irldrive.rewards.StateReward`) is an argument of the chunk, so the IRL loop's repeated calls (new
reward of the same kind, same config) compile nothing new.

For the IRL loop: `train(config, w, params, init=previous.state)` continues the previous learner (its
networks, optimizer, replay and roads; the replay's transitions are relabelled with the new w, since
rewards are computed when sampled) for a new session whose epsilon decays again from epsilon_start.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.config import differing_fields
from irldrive.errors import UserError
from irldrive.rewards import StateReward, as_reward, reward_vector
from irldrive.rl.checkpoint import checkpoint_configs, load_session, save_checkpoint, save_q_network
from irldrive.rl.config import DQNConfig
from irldrive.rl.dqn import TrainState, chunk_function, continue_session, init_train_state
from irldrive.rl.monitor import MetricsLog, chunk_record
from irldrive.rl.network import QNetwork
from irldrive.rl.selection import Selection, after_chunk, start_selection, validation_record
from irldrive.runfiles import CHECKPOINT_DIR, CHECKPOINT_FILE, Q_NETWORK_FILE
from irldrive.sim.params import SimParams


@dataclasses.dataclass(frozen=True)
class TrainResult:
    """What a session returns."""

    state: TrainState
    """The final training state; pass it as `init` to continue in a new session."""
    selection: Selection
    """The session's candidates for its result and their best validation score."""
    metrics: list[dict[str, Any]]
    """One record per chunk of this call (see `irldrive.rl.monitor.chunk_record`)."""
    seconds: float
    """Wall time of this call (s), compilation included."""

    @property
    def q_network(self) -> QNetwork:
        """The session's result: the validation-best network, online or averaged
        (`DQNConfig.validation_episodes`), or the last online one when no chunk was validated."""
        return self.selection.best if self.selection.validated else self.state.online


def _check_network(q: QNetwork, config: DQNConfig, params: SimParams, what: str) -> None:
    if q.hidden != config.hidden or q.n_features != params.n_features:
        raise UserError(
            f"{what}: a Q-network of {q.n_features} inputs and hidden layers {list(q.hidden)}, but the "
            f"config asks for {params.n_features} inputs and {list(config.hidden)}"
        )


def _start_state(config: DQNConfig, params: SimParams, init: TrainState | QNetwork | None) -> TrainState:
    if init is None:
        return init_train_state(config, params)
    if isinstance(init, QNetwork):
        _check_network(init, config, params, "init")
        return init_train_state(config, params, online=init)
    if isinstance(init, TrainState):
        _check_network(init.online, config, params, "init")
        if init.obs_bins.shape[0] != config.n_envs or init.replay.actions.shape[0] != config.buffer_size:
            raise UserError(
                f"init: a training state of {init.obs_bins.shape[0]} roads and a replay of "
                f"{init.replay.actions.shape[0]}, but the config asks for n_envs={config.n_envs} "
                f"and buffer_size={config.buffer_size}"
            )
        return continue_session(init)
    raise UserError(f"init: expected a TrainState or a QNetwork, got {type(init).__name__}")


def _config_differences(a: DQNConfig, b: DQNConfig) -> list[str]:
    return [
        f"{name}: {getattr(a, name)!r} -> {getattr(b, name)!r}"
        for name in differing_fields(a, b)
        if name != "checkpoint_every"
    ]


def train(
    config: DQNConfig,
    reward: StateReward | np.ndarray | jax.Array,
    params: SimParams | None = None,
    *,
    init: TrainState | QNetwork | None = None,
    out_dir: Path | str | None = None,
    resume: bool = False,
    progress: bool = False,
    tensorboard: bool = False,
    on_chunk: Callable[[dict[str, Any]], None] | None = None,
) -> TrainResult:
    """Train a DQN on the reward r(s') for one session of config.total_steps env steps.

    reward: a `StateReward`, or (n_features,) weights w of the linear reward w·phi (validated: right
      length, finite).
    init: None for a fresh network from config.seed; a QNetwork to start from its parameters (fresh
      optimizer and replay); a TrainState (e.g. `previous.state`) to continue that learner.
    out_dir: if given, writes out_dir/metrics.jsonl, out_dir/checkpoints/latest.npz (every
      config.checkpoint_every chunks, at the end and on Ctrl-C) and out_dir/q_network.npz at the end.
    resume: continue the session checkpointed in out_dir exactly where it stopped (same config and
      reward required); without it, an out_dir that already holds a checkpoint is refused.
    on_chunk: called with each chunk's metrics record (after its checkpoint, if any).
    """
    params = SimParams() if params is None else params
    train_params = config.training_params(params)
    r = as_reward(reward, params, source="reward weights")
    r_vector = reward_vector(r)
    out = None if out_dir is None else Path(out_dir)
    ckpt = None if out is None else out / CHECKPOINT_DIR / CHECKPOINT_FILE
    log = MetricsLog(out, tensorboard=tensorboard)
    if resume:
        if ckpt is None or not ckpt.exists():
            raise UserError(f"--resume: no checkpoint to resume in {out}")
        if init is not None:
            raise UserError(
                "resume and init exclude each other: a resumed session starts from its checkpoint"
            )
        saved_config, saved_params = checkpoint_configs(ckpt)
        diff = _config_differences(saved_config, config)
        if diff or saved_params != params:
            what = "; ".join(diff) if diff else "the simulator parameters differ"
            raise UserError(f"{ckpt}: cannot resume with another config ({what})")
        state, selection, saved_w = load_session(ckpt, config=config, params=params)
        if not np.array_equal(saved_w, r_vector):
            raise UserError(f"{ckpt}: cannot resume with another reward than the run's")
        log.truncate(int(state.step) * config.n_envs)
    else:
        if ckpt is not None and ckpt.exists():
            raise UserError(f"{out} already holds a training run; resume it or choose another directory")
        state = _start_state(config, train_params, init)
        selection = start_selection(state.online)
        log.truncate(-1)  # records of an attempt killed before its first checkpoint

    # the learner trains and validates in config.training_params(params); the saved files keep params
    chunk = chunk_function(config, train_params)
    budget = config.session_iterations()
    budget_arr = jnp.int32(budget)
    per_chunk = config.chunk_iterations
    records: list[dict[str, Any]] = []
    start = time.perf_counter()
    bar = training_bar(progress, total=budget * config.n_envs, done=int(state.step) * config.n_envs)

    def checkpoint(state: TrainState, selection: Selection) -> None:
        if ckpt is not None:
            save_checkpoint(ckpt, state, selection=selection, weights=r_vector, config=config, params=params)

    n_chunks = 0
    try:
        while int(state.step) < budget:
            t0 = time.perf_counter()
            new_state, m = chunk(state, r, budget_arr)
            jax.block_until_ready(new_state)
            seconds = time.perf_counter() - t0
            new_selection, scores, kept = after_chunk(
                selection,
                new_state.online,
                r,
                config,
                train_params,
                step=int(new_state.step),
                budget=budget,
                pad=train_params == params,
            )
            state, selection = new_state, new_selection  # together: a Ctrl-C saves a consistent pair
            n_chunks += 1
            record = chunk_record(
                m,
                env_steps=int(state.step) * config.n_envs,
                updates=int(state.n_updates),
                chunk_env_steps=per_chunk * config.n_envs,
                seconds=seconds,
                wall=time.perf_counter() - start,
            )
            record.update(validation_record(scores, kept))
            if int(state.step) >= budget or n_chunks % config.checkpoint_every == 0:
                checkpoint(state, selection)
            records.append(record)
            log.write(record)
            if bar is not None:
                bar.advance(record)
            if on_chunk is not None:
                on_chunk(record)
    except KeyboardInterrupt:
        checkpoint(state, selection)  # the last completed chunk: --resume continues from here
        raise
    finally:
        log.close()
        if bar is not None:
            bar.stop()
    result = TrainResult(
        state=state, selection=selection, metrics=records, seconds=time.perf_counter() - start
    )
    if out is not None:
        save_q_network(out / Q_NETWORK_FILE, result.q_network, config=config, params=params)
    return result


class TrainingBar:
    """A rich progress bar over env steps, showing the latest return and collision rate."""

    def __init__(self, total: int, done: int) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._progress = Progress(
            TextColumn("[bold]DQN[/bold] {task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("env steps, {task.fields[rate]}/s"),
            TimeElapsedColumn(),
            TextColumn("left"),
            TimeRemainingColumn(),
        )
        self._task = self._progress.add_task("", total=total, completed=done, rate="-")
        self._done = done
        self._progress.start()

    def advance(self, record: dict[str, Any]) -> None:
        ret, coll = record["episode_return"], record["collision_rate"]
        desc = "" if ret is None else f"return {ret:7.2f} collisions {100 * coll:5.1f}%"
        rate = record["steps_per_second"]
        self._progress.update(
            self._task,
            completed=record["env_steps"],
            description=desc,
            rate="-" if rate is None else f"{rate:,.0f}",
        )

    def stop(self) -> None:
        self._progress.stop()


def training_bar(enabled: bool, *, total: int, done: int) -> TrainingBar | None:
    return TrainingBar(total, done) if enabled else None
