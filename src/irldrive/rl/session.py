"""`train`: one DQN session on the reward w·phi, the Python side of the jitted loop.

A *session* is `config.total_steps` env steps (rounded up to whole chunks of `config.chunk_steps`):
`total_steps / n_envs` vector steps, and an update round every `train_frequency` of them. Python runs
the compiled chunk (see `irldrive.rl.loop`) once per chunk and, between chunks, streams the metrics,
advances the progress bar and writes the checkpoint. Once epsilon has decayed it also scores each
chunk's online network and the running average of the chunk networks on seeded validation roads
(the share of episodes without a collision, then the mean return under w;
`DQNConfig.validation_metric`, `DQNConfig.snapshot_average`) and keeps the best network as the
session's result (`TrainResult.q_network`; `DQNConfig.validation_episodes`), while training
continues from the last online one. The reward weights are an array argument of the compiled
chunk, so the IRL loop's repeated calls (new w, same config) compile nothing new.

For the IRL loop: `train(config, w, params, init=previous.state)` continues the previous learner (its
networks, optimizer, replay and roads; the replay's transitions are relabelled with the new w, since
rewards are computed when sampled) for a new session whose epsilon decays again from epsilon_start.

What "one DQN iteration" is: the paper's "6 IRL iterations with 3000 inner loop iterations each" does
not say what an inner iteration is. Here the budget of one RL step of the IRL loop is one session,
counted in env steps (`config.total_steps`), and its gradient updates follow from it
(`config.session_updates()`). Read as Mnih et al.'s training step (one env step, one minibatch update),
3000 inner iterations are 3000 updates: about `total_steps = 3000 * n_envs / gradient_steps` (48,000
env steps at the defaults, plus the warm-up). Measured here that is far too little to learn to drive
(after ~3,000 updates the training episodes still collided ~80% of the time); the default session,
800,000 env steps and ~49,700 updates, is what the lead's IRL budget should be weighed against.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.config import differing_fields
from irldrive.errors import UserError
from irldrive.rewards import check_weights
from irldrive.rl.checkpoint import checkpoint_configs, load_checkpoint, save_checkpoint, save_q_network
from irldrive.rl.config import DQNConfig
from irldrive.rl.loop import chunk_function
from irldrive.rl.monitor import MetricsLog, chunk_record
from irldrive.rl.network import QNetwork
from irldrive.rl.state import TrainState, continue_session, init_train_state
from irldrive.runfiles import CHECKPOINT_DIR, CHECKPOINT_FILE, Q_NETWORK_FILE
from irldrive.sim.params import SimParams

if TYPE_CHECKING:  # eval imports rl.network: at run time, imported where validated
    from irldrive.eval.rollouts import ValidationScore


@dataclasses.dataclass(frozen=True)
class TrainResult:
    """What a session returns."""

    state: TrainState
    """The final training state; pass it as `init` to continue in a new session."""
    metrics: list[dict[str, Any]]
    """One record per chunk of this call (see `irldrive.rl.monitor.chunk_record`)."""
    seconds: float
    """Wall time of this call (s), compilation included."""

    @property
    def q_network(self) -> QNetwork:
        """The session's result: the validation-best network, online or averaged
        (`DQNConfig.validation_episodes`), or the last online one when no chunk was validated."""
        return self.state.best_online if bool(np.isfinite(self.state.best_score).all()) else self.state.online


def _check_network(q: QNetwork, config: DQNConfig, params: SimParams, what: str) -> None:
    if q.hidden != config.hidden or q.n_features != params.n_features or q.quantiles != config.quantiles:
        raise UserError(
            f"{what}: a Q-network of {q.n_features} inputs, hidden layers {list(q.hidden)} and "
            f"{q.quantiles} quantiles per action, but the config asks for {params.n_features} inputs, "
            f"{list(config.hidden)} and {config.quantiles} (dqn.quantiles)"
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
    weights: np.ndarray | jax.Array,
    params: SimParams | None = None,
    *,
    init: TrainState | QNetwork | None = None,
    out_dir: Path | str | None = None,
    resume: bool = False,
    progress: bool = False,
    tensorboard: bool = False,
    on_chunk: Callable[[dict[str, Any]], None] | None = None,
) -> TrainResult:
    """Train a DQN on the reward r = w·phi(s') for one session of config.total_steps env steps.

    weights: (n_features,) reward weights (validated: right length, finite).
    init: None for a fresh network from config.seed; a QNetwork to start from its parameters (fresh
      optimizer and replay); a TrainState (e.g. `previous.state`) to continue that learner.
    out_dir: if given, writes out_dir/metrics.jsonl, out_dir/checkpoints/latest.npz (every
      config.checkpoint_every chunks, at the end and on Ctrl-C) and out_dir/q_network.npz at the end.
    resume: continue the session checkpointed in out_dir exactly where it stopped (same config and
      weights required); without it, an out_dir that already holds a checkpoint is refused.
    on_chunk: called with each chunk's metrics record (after its checkpoint, if any).
    """
    params = SimParams() if params is None else params
    train_params = config.training_params(params)
    w = jnp.asarray(check_weights(np.asarray(weights), params, source="reward weights"))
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
        state, saved_w = load_checkpoint(ckpt, config=config, params=params)
        if not np.array_equal(saved_w, np.asarray(w)):
            raise UserError(f"{ckpt}: cannot resume with other reward weights than the run's")
        log.truncate(int(state.step) * config.n_envs)
    else:
        if ckpt is not None and ckpt.exists():
            raise UserError(f"{out} already holds a training run; resume it or choose another directory")
        state = _start_state(config, train_params, init)
        log.truncate(-1)  # records of an attempt killed before its first checkpoint

    # the learner trains and validates in config.training_params(params); the saved files keep params
    chunk = chunk_function(config, train_params)
    budget = config.session_iterations()
    budget_arr = jnp.int32(budget)
    per_chunk = config.chunk_iterations
    records: list[dict[str, Any]] = []
    start = time.perf_counter()
    bar = training_bar(progress, total=budget * config.n_envs, done=int(state.step) * config.n_envs)

    def checkpoint(s: TrainState) -> None:
        if ckpt is not None:
            save_checkpoint(ckpt, s, weights=np.asarray(w), config=config, params=params)

    n_chunks = 0
    try:
        while int(state.step) < budget:
            t0 = time.perf_counter()
            new_state, m = chunk(state, w, budget_arr)
            jax.block_until_ready(new_state)
            seconds = time.perf_counter() - t0
            state, scores, kept = _validate(
                _average(new_state, config), w, config, train_params, budget, pad=train_params == params
            )
            n_chunks += 1
            record = chunk_record(
                m,
                env_steps=int(state.step) * config.n_envs,
                updates=int(state.n_updates),
                chunk_env_steps=per_chunk * config.n_envs,
                seconds=seconds,
                wall=time.perf_counter() - start,
            )
            record.update(_validation_record(scores, kept))
            if int(state.step) >= budget or n_chunks % config.checkpoint_every == 0:
                checkpoint(state)
            records.append(record)
            log.write(record)
            if bar is not None:
                bar.advance(record)
            if on_chunk is not None:
                on_chunk(record)
    except KeyboardInterrupt:
        checkpoint(state)  # the last completed chunk: --resume continues from here
        raise
    finally:
        log.close()
        if bar is not None:
            bar.stop()
    result = TrainResult(state=state, metrics=records, seconds=time.perf_counter() - start)
    if out is not None:
        save_q_network(out / Q_NETWORK_FILE, result.q_network, config=config, params=params)
    return result


def _average(state: TrainState, config: DQNConfig) -> TrainState:
    """Blend the chunk's online network into the running average (`DQNConfig.snapshot_average`)."""
    a = config.snapshot_average
    if a == 0.0:
        return state
    average = jax.tree.map(lambda m, o: (1.0 - a) * m + a * o, state.average_online, state.online)
    return state._replace(average_online=average)


def _validate(
    state: TrainState, w: jax.Array, config: DQNConfig, params: SimParams, budget: int, *, pad: bool
) -> tuple[TrainState, dict[str, ValidationScore], str | None]:
    """After a chunk: if it is validated (`DQNConfig.validates_at`), score the online network and (with
    `snapshot_average`) the average of the chunk networks on the validation roads, and keep the one of
    them that is at least as good as the best so far (`DQNConfig.validation_metric`; ties keep the
    later one, the average after the online network). Returns (state, the scores by candidate name,
    "online" or "average" if one of this chunk's networks became the best, else None). pad: run the
    validation in the batches of the run's other rollouts (`irldrive.eval.rollouts.ROLLOUT_BATCH`), which
    share its program only where the training traffic is the simulator's own."""
    if not config.validates_at(int(state.step), budget):
        return state, {}, None
    from irldrive.eval.rollouts import greedy_validation

    candidates = {"online": state.online}
    if config.snapshot_average > 0:
        candidates["average"] = state.average_online
    scores: dict[str, ValidationScore] = {}
    kept = None
    for name, network in candidates.items():
        score = greedy_validation(
            network, w, params, episodes=config.validation_episodes, seed=config.validation_seed, pad=pad
        )
        scores[name] = score
        safety = score.collision_free if config.validation_metric == "collisions" else 0.0
        key = np.asarray([safety, score.mean_return], np.float32)
        if tuple(key) >= tuple(np.asarray(state.best_score)):
            state = state._replace(best_online=network, best_score=jnp.asarray(key))
            kept = name
    return state, scores, kept


def _validation_record(scores: dict[str, ValidationScore], kept: str | None) -> dict[str, Any]:
    """The metrics.jsonl fields of a chunk's validation (None where the chunk was not validated)."""
    online, average = scores.get("online"), scores.get("average")
    return {
        "validation_return": None if online is None else online.mean_return,
        "validation_collision_free": None if online is None else online.collision_free,
        "average_validation_return": None if average is None else average.mean_return,
        "average_validation_collision_free": None if average is None else average.collision_free,
        "validation_best": kept,  # the network the session keeps so far: "online", "average" or None
    }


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
