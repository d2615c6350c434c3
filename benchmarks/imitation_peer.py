"""The `imitation` library as a peer: its BC, GAIL and AIRL beside irldrive's BC and projection IRL on
the ground-truth benchmark, from the same demonstrations, scored on the same held-out roads.

    make bench-imitation BENCH_ARGS="--quick"       (its own venv: imitation 1.0 pins gymnasium 0.29)
    .venv-imitation/bin/python benchmarks/imitation_peer.py [--gen-steps 1000000] [--seeds 1] [--quick]

Protocol (the `irldrive benchmark-irl` one, `irldrive.groundtruth.benchmark`, reused through its
`Benchmark`; see docs/imitation.md):

    reward      --reward (default keep_right), its optimal expert from the expert cache
    demos       the first --demos (90) demonstrations of seed s (`Benchmark.demos`): for irldrive the
                run's own input; for imitation the same episodes as `Transitions` (obs = phi (208,)
                float32, the expert's action, the next phi, done at each episode's last step)
    irldrive    `Benchmark.run` of bc and projection (result.json in --out/irldrive: a finished run is
                read back: delete --out/irldrive/runs to time them again); BC's curve: BC trained afresh
                for 1, 2, 5, 10 epochs (warm: compiled by then); projection's: each iteration's
                policy pi(i) scored, at the loop's cumulative seconds up to it
    imitation   BC (policy 160-160, the benchmark's BC budget: epochs, batch, learning rate), GAIL and
                AIRL (generator: SB3 PPO with net_arch [160, 160] on irldrive/Highway-v0, 8 roads;
                --gen-steps env steps), each scored at checkpoints along its training
    score       every policy on eval.episodes held-out roads of eval.seed in the normal and the harder
                traffic (`Benchmark.evaluate_on`, `groundtruth.score.score`): an SB3 policy acts inside
                irldrive's jitted rollout through `jax.pure_callback`, one torch call per step for the
                whole batch of roads (`CallbackPolicy`); the same path scores irldrive's own BC network
                once more and the script checks it matches the usual score ("callback check")

Wall time is learning only (scoring at checkpoints is left out), on one core: XLA and PyTorch each run
one thread. "time to L" of a pair of methods is when each first reaches level L on the held-out score,
L = 0.9 where both reach it, else the best score the weaker of the two reaches.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

os.environ.setdefault("TQDM_DISABLE", "1")  # imitation's round bars

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import torch
from rich.console import Console
from rich.table import Table

import irldrive.envs
from irldrive.cpu_threads import limit_xla_threads, requested_threads
from irldrive.groundtruth.benchmark import BC, Benchmark, RunKey, first_episodes
from irldrive.groundtruth.catalog import resolve_reward
from irldrive.groundtruth.score import mean_ci95, score
from irldrive.groundtruth.settings import load_config
from irldrive.io import atomic_write_text
from irldrive.irl.core import IRLHistory
from irldrive.irl.loop import load_iteration_network, rl_step_dqn
from irldrive.jaxcache import enable_compilation_cache
from irldrive.rl.network import QNetwork
from irldrive.runfiles import STATE_FILE, irl_dir
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch, Policy

PROJECTION = "projection"
ADVERSARIAL = "adversarial"
IRL_ROWS = (("irldrive projection", PROJECTION), ("irldrive adversarial", ADVERSARIAL))
"""irldrive's IRL methods the script can run, with their rows' names."""
LEVEL = 0.9
RESULTS_FILE = "imitation_peer.json"
IMITATION = (
    ("imitation BC", "bc"),
    ("GAIL", "gail"),
    ("AIRL", "airl"),
    ("GAIL fixed horizon", "gail-fixed"),
    ("AIRL fixed horizon", "airl-fixed"),
)
"""imitation's rows and their --methods names ("-fixed": `AbsorbAfterCollision`)."""
PAIRS = (
    ("irldrive BC", "imitation BC"),
    *((ours, name) for ours, _ in IRL_ROWS for name, method in IMITATION if method != "bc"),
)
"""The pairs whose times to a score level are compared (each irldrive method against its peer)."""


# ---------------------------------------------------------------------------- policies and scores


class CallbackPolicy:
    """A batch policy on the host, `act(phi (B, n_features) float32) -> (B,) actions`, as an irldrive
    `Policy` (key, state, obs) -> () int32: `jax.pure_callback` with vmap_method="broadcast_all", so
    the rollout's vmap over roads calls `act` once per step with every road's features. `act` may be
    swapped between evaluations; `policy` stays the same function (one compilation)."""

    def __init__(self, params: SimParams) -> None:
        self.act: Callable[[np.ndarray], np.ndarray] | None = None
        self._offsets = np.arange(params.n_sensors) * params.n_bins
        self._n_features = params.n_features

        def policy(key: jax.Array, state: Any, obs: Any) -> jax.Array:
            del key, state
            out = jax.ShapeDtypeStruct((), jnp.int32)
            return jax.pure_callback(self._host, out, obs.bins, vmap_method="broadcast_all")

        self.policy: Policy = policy

    def features(self, bins: np.ndarray) -> np.ndarray:
        """(..., n_sensors) bins -> (..., n_features) float32 one-hot phi, as the env observes it."""
        b = np.asarray(bins, np.int64)
        phi = np.zeros((*b.shape[:-1], self._n_features), np.float32)
        np.put_along_axis(phi, b + self._offsets, 1.0, axis=-1)
        return phi

    def _host(self, bins: np.ndarray) -> np.ndarray:
        assert self.act is not None
        flat = np.asarray(bins).reshape(-1, bins.shape[-1])
        actions = np.asarray(self.act(self.features(flat)), np.int32)
        return actions.reshape(bins.shape[:-1])


def sb3_act(policy: Any) -> Callable[[np.ndarray], np.ndarray]:
    """The deterministic (greedy) action of an SB3 policy, for a batch of features."""

    def act(phi: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            actions, _ = policy.predict(phi, deterministic=True)
        return np.asarray(actions)

    return act


def q_act(q: QNetwork, params: SimParams) -> Callable[[np.ndarray], np.ndarray]:
    """irldrive's greedy Q-network policy as a host batch policy (for the callback check): the bins
    read back from phi, then the very computation of `eval.rollouts.greedy_policy`."""
    greedy = jax.jit(lambda bins: jnp.argmax(q.q_values_from_bins(bins), axis=-1))
    shape = (params.n_sensors, params.n_bins)
    return lambda phi: np.asarray(greedy(jnp.asarray(phi.reshape(-1, *shape).argmax(-1), jnp.int32)))


class Scored(NamedTuple):
    """A policy's score in one traffic setting."""

    score: float
    ci95: tuple[float, float]
    collision_rate: float


def score_on(bm: Benchmark, agent: Any, traffic: str = "normal") -> Scored:
    """`agent` on the benchmark's held-out roads of a traffic setting, scored against its expert."""
    sc = score(bm.evaluate_on(agent, bm.params[traffic]), bm.reference(traffic))
    return Scored(sc.score, sc.ci95, sc.collision_rate)


class Clock:
    """Learning time with the scoring at checkpoints left out."""

    def __init__(self) -> None:
        self.start, self.paused = time.perf_counter(), 0.0

    def seconds(self) -> float:
        return time.perf_counter() - self.start - self.paused

    def pause(self, fn: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        try:
            return fn()
        finally:
            self.paused += time.perf_counter() - t0


# ---------------------------------------------------------------------------- imitation's side


def transitions(batch: EpisodeBatch, cb: CallbackPolicy, *, horizon: int | None = None) -> Any:
    """The demonstration episodes as imitation `Transitions` (s_t, a_t, s_t+1, done at the end);
    with a `horizon`, an episode that ended in a collision goes on in the absorbing state up to it
    (`AbsorbAfterCollision`, action 0 there)."""
    from imitation.data.types import Transitions

    obs, acts, nxt, dones = [], [], [], []
    for e in range(batch.length.shape[0]):
        n = int(batch.length[e])
        phi = cb.features(np.asarray(batch.bins[e, : n + 1]))
        a = np.asarray(batch.actions[e, :n], np.int64)
        if horizon is not None and n < horizon:
            phi = np.concatenate([phi, np.zeros((horizon - n, phi.shape[1]), np.float32)])
            a = np.concatenate([a, np.zeros(horizon - n, np.int64)])
        obs.append(phi[:-1])
        nxt.append(phi[1:])
        acts.append(a)
        dones.append(np.arange(len(a)) == len(a) - 1)
    count = sum(len(a) for a in acts)
    return Transitions(
        obs=np.concatenate(obs),
        acts=np.concatenate(acts),
        infos=np.array([{}] * count, dtype=object),
        next_obs=np.concatenate(nxt),
        dones=np.concatenate(dones),
    )


class AbsorbAfterCollision(gym.Wrapper):  # type: ignore[type-arg]
    """A fixed horizon of `params.max_steps` steps: after a collision the episode goes on in an
    absorbing state (phi all zeros, which no road gives: a road's phi holds n_sensors ones) with
    reward 0 until it is truncated at the horizon. imitation's adversarial methods assume a fixed
    horizon: where a collision ends the episode, a learned reward below zero makes crashing pay."""

    def __init__(self, env: gym.Env, horizon: int) -> None:  # type: ignore[type-arg]
        super().__init__(env)
        self.horizon = horizon
        self._t, self._absorbed = 0, False

    def reset(self, **kwargs: Any) -> Any:
        self._t, self._absorbed = 0, False
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> Any:
        self._t += 1
        end = self._t >= self.horizon
        if self._absorbed:
            return np.zeros(self.observation_space.shape, np.float32), 0.0, False, end, {}
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._absorbed = bool(terminated)
        return obs, reward, False, truncated or end, info


def make_venv(params: SimParams, n_envs: int, seed: int, *, fixed_horizon: bool = False) -> Any:
    """n_envs roads of irldrive/Highway-v0 (gymnasium 0.29) in SB3's DummyVecEnv (each with
    `AbsorbAfterCollision` if `fixed_horizon`)."""
    from imitation.data.wrappers import RolloutInfoWrapper
    from stable_baselines3.common.vec_env import DummyVecEnv

    def make() -> gym.Env:  # type: ignore[type-arg]
        env = gym.make(irldrive.envs.ENV_ID, params=params)
        if fixed_horizon:
            env = AbsorbAfterCollision(env, params.max_steps)
        return RolloutInfoWrapper(env)

    venv = DummyVecEnv([make] * n_envs)
    venv.seed(seed)
    return venv


def quiet_logger(folder: Path) -> Any:
    from imitation.util import logger

    return logger.configure(folder=folder, format_strs=["csv"])


def epoch_marks(epochs: int) -> list[int]:
    """The epochs at which BC is scored: 1, 2, 5, 10, 20, ... and the last."""
    return sorted({e for e in (1, 2, 5, *range(10, epochs + 1, 10), epochs) if e <= epochs})


def imitation_bc(
    bm: Benchmark, demos: Any, *, epochs: int, seed: int, cb: CallbackPolicy, log_dir: Path
) -> dict[str, Any]:
    """imitation's BC (policy 160-160, the benchmark's batch size and learning rate) scored after
    epochs 1, 2, 5, 10, 20, ... up to `epochs`."""
    from imitation.algorithms import bc
    from stable_baselines3.common.policies import ActorCriticPolicy

    env = gym.make(irldrive.envs.ENV_ID, params=bm.config.sim)
    torch.manual_seed(seed)
    settings = bm.bench.bc
    policy = ActorCriticPolicy(
        env.observation_space,
        env.action_space,
        lr_schedule=lambda _: settings.learning_rate,
        net_arch=[160, 160],
    )
    trainer = bc.BC(
        observation_space=env.observation_space,
        action_space=env.action_space,
        rng=np.random.default_rng(seed),
        policy=policy,
        demonstrations=demos,
        batch_size=min(settings.batch_size, len(demos)),
        optimizer_kwargs={"lr": settings.learning_rate},
        device="cpu",
        custom_logger=quiet_logger(log_dir),
    )
    curve, done, clock = [], 0, Clock()
    for mark in epoch_marks(epochs):
        trainer.train(n_epochs=mark - done, progress_bar=False, log_interval=10**9)
        done = mark
        cb.act = sb3_act(trainer.policy)
        s = clock.pause(lambda: score_on(bm, cb.policy))
        curve.append({"seconds": clock.seconds(), "env_steps": 0, "epochs": mark, "score": s.score})
    return finish(bm, cb, curve, env_steps=0)


def imitation_adversarial(
    bm: Benchmark,
    demos: Any,
    *,
    algo: str,
    gen_steps: int,
    n_envs: int,
    n_steps: int,
    checkpoints: int,
    seed: int,
    cb: CallbackPolicy,
    log_dir: Path,
    fixed_horizon: bool = False,
) -> dict[str, Any]:
    """GAIL or AIRL with SB3 PPO (net_arch [160, 160]) as the generator for `gen_steps` env steps,
    scored about `checkpoints` times along the way; `fixed_horizon`: the generator's roads and the
    demonstrations go on in an absorbing state after a collision (`AbsorbAfterCollision`)."""
    from imitation.algorithms.adversarial.airl import AIRL
    from imitation.algorithms.adversarial.gail import GAIL
    from imitation.rewards.reward_nets import BasicRewardNet, BasicShapedRewardNet
    from imitation.util.networks import RunningNorm
    from stable_baselines3 import PPO

    torch.manual_seed(seed)
    venv = make_venv(bm.config.sim, n_envs, seed, fixed_horizon=fixed_horizon)
    gamma = bm.config.dqn.gamma
    learner = PPO(
        "MlpPolicy",
        venv,
        n_steps=n_steps,
        batch_size=min(256, n_steps * n_envs),
        n_epochs=5,
        learning_rate=3e-4,
        gamma=gamma,
        ent_coef=0.0,
        policy_kwargs={"net_arch": [160, 160]},
        seed=seed,
        device="cpu",
    )
    net_cls = BasicRewardNet if algo == "GAIL" else BasicShapedRewardNet
    reward_net = net_cls(venv.observation_space, venv.action_space, normalize_input_layer=RunningNorm)
    trainer_cls = GAIL if algo == "GAIL" else AIRL
    round_steps = n_steps * n_envs
    trainer = trainer_cls(
        demonstrations=demos,
        demo_batch_size=min(1024, len(demos)),
        gen_replay_buffer_capacity=2 * round_steps,
        n_disc_updates_per_round=4,
        venv=venv,
        gen_algo=learner,
        reward_net=reward_net,
        # Else an episode ends at a collision (docs/imitation.md); fixed: imitation checks it is.
        allow_variable_horizon=not fixed_horizon,
        custom_logger=quiet_logger(log_dir),
        log_dir=log_dir,
    )
    rounds = max(1, gen_steps // round_steps)
    every = max(1, rounds // checkpoints)
    curve: list[dict[str, Any]] = []
    clock = Clock()

    def checkpoint(r: int) -> None:
        if (r + 1) % every and r + 1 != rounds:
            return
        cb.act = sb3_act(learner.policy)
        s = clock.pause(lambda: score_on(bm, cb.policy))
        curve.append({"seconds": clock.seconds(), "env_steps": (r + 1) * round_steps, "score": s.score})

    trainer.train(rounds * round_steps, callback=checkpoint)
    cb.act = sb3_act(learner.policy)
    row = finish(bm, cb, curve, env_steps=rounds * round_steps)
    # The generator's reward on the expert's own transitions: below 0, ending an episode early pays
    # (the variable-horizon caveat of imitation's docs; an episode here ends at a collision).
    reward = trainer.reward_train.predict_processed(demos.obs, demos.acts, demos.next_obs, demos.dones)
    row["generator_reward_on_demos"] = float(np.mean(reward))
    return row


def finish(
    bm: Benchmark, cb: CallbackPolicy, curve: list[dict[str, Any]], *, env_steps: int
) -> dict[str, Any]:
    """The last checkpoint's policy (cb.act) scored in both traffic settings."""
    normal, harder = score_on(bm, cb.policy), score_on(bm, cb.policy, "harder")
    return {
        "score": normal.score,
        "score_ci95_scenarios": list(normal.ci95),
        "collision_rate": normal.collision_rate,
        "harder_score": harder.score,
        "harder_collision_rate": harder.collision_rate,
        "seconds": curve[-1]["seconds"],
        "env_steps": env_steps,
        "curve": curve,
    }


# ---------------------------------------------------------------------------- irldrive's side


def irldrive_run(bm: Benchmark, method: str, demos: int, seed: int, console: Console) -> dict[str, Any]:
    """`Benchmark.run` of an irldrive method (read back where it finished before), as a row; for an
    IRL method with the curve of its iterations' policies."""
    key = RunKey(method, demos, seed)
    result = bm.run(key, max_demos=demos, say=lambda m: console.print(f"  {key.name}: {m}", highlight=False))
    steps = 0
    curve = [{"seconds": result["seconds"], "env_steps": 0, "score": result["normal"]["score"]}]
    if method == BC:
        curve = bc_curve(bm, key) + curve
    if method in (PROJECTION, ADVERSARIAL):
        history = IRLHistory.load(irl_dir(bm.run_dir(key)) / STATE_FILE)
        per_iteration = rl_step_dqn(bm.config).total_steps
        steps = history.done * per_iteration
        elapsed = np.cumsum(history.seconds)
        curve = [
            {
                "seconds": float(elapsed[i]),
                "env_steps": i * per_iteration,
                "iteration": i,
                "score": score_on(bm, load_iteration_network(irl_dir(bm.run_dir(key)), i)).score,
            }
            for i in range(1, history.done + 1)
        ]
    return {
        "score": result["normal"]["score"],
        "score_ci95_scenarios": result["normal"]["score_ci95_scenarios"],
        "collision_rate": result["normal"]["collision_rate"],
        "harder_score": result["harder"]["score"],
        "harder_collision_rate": result["harder"]["collision_rate"],
        "seconds": result["seconds"],
        "env_steps": steps,
        "curve": curve,
    }


def bc_curve(bm: Benchmark, key: RunKey) -> list[dict[str, Any]]:
    """irldrive's BC trained afresh for 1, 2, 5, ... epochs short of its full budget (`Benchmark.learn`
    with the epochs set; compiled already by the full run, so these times leave compilation out)."""
    batch = first_episodes(bm.demos(key.seed, key.demos), key.demos)
    pairs = int(np.asarray(batch.length).sum())
    curve = []
    for epochs in epoch_marks(bm.bench.bc.epochs_for(pairs))[:-1]:
        short = copy.copy(bm)
        short.bench = replace(bm.bench, bc=replace(bm.bench.bc, epochs=epochs, min_updates=1))
        learned = short.learn(key, batch, say=lambda _m: None)
        s = score_on(bm, learned.agent)
        curve.append({"seconds": learned.seconds, "env_steps": 0, "epochs": epochs, "score": s.score})
    return curve


def callback_check(bm: Benchmark, batch: EpisodeBatch, seed: int, cb: CallbackPolicy) -> dict[str, float]:
    """irldrive's BC network scored the usual way and through `CallbackPolicy`: the two must agree."""
    learned = bm.learn(RunKey(BC, int(batch.length.shape[0]), seed), batch, say=lambda _m: None)
    cb.act = q_act(learned.agent, bm.config.sim)  # type: ignore[arg-type]
    usual, via = score_on(bm, learned.agent), score_on(bm, cb.policy)
    return {"usual": usual.score, "callback": via.score, "difference": abs(usual.score - via.score)}


# ---------------------------------------------------------------------------- the comparison


def time_to(curve: list[dict[str, Any]], level: float) -> float | None:
    """Seconds of the first checkpoint whose score reaches `level` (None if none does)."""
    return next((c["seconds"] for c in curve if c["score"] >= level - 1e-12), None)


def ratio_lines(rows: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Per pair (irldrive method, imitation method), over seeds: the level both reach (0.9, or the
    best the weaker reaches), the mean time each takes to reach it and their ratio."""
    out = []
    for ours, theirs in PAIRS:
        if ours not in rows or theirs not in rows:
            continue
        per_seed = []
        for a, b in zip(rows[ours], rows[theirs], strict=True):
            best_a = max(c["score"] for c in a["curve"])
            best_b = max(c["score"] for c in b["curve"])
            level = LEVEL if min(best_a, best_b) >= LEVEL else min(best_a, best_b)
            per_seed.append((level, time_to(a["curve"], level), time_to(b["curve"], level)))
        t_a = float(np.mean([p[1] for p in per_seed]))
        t_b = float(np.mean([p[2] for p in per_seed]))
        out.append(
            {
                "irldrive": ours,
                "imitation": theirs,
                "level": float(np.mean([p[0] for p in per_seed])),
                "irldrive_seconds": t_a,
                "imitation_seconds": t_b,
                "ratio": t_b / t_a if t_a > 0 else math.inf,
            }
        )
    return out


def summary(name: str, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One table row: the mean over seeds; the interval over scenarios (one seed) or seeds."""
    scores = [r["score"] for r in runs]
    mean, half = mean_ci95(scores)
    ci = runs[0]["score_ci95_scenarios"] if len(runs) == 1 else [mean - half, mean + half]
    return {
        "method": name,
        "seeds": len(runs),
        "score": mean,
        "score_ci95": ci,
        "collision_rate": float(np.mean([r["collision_rate"] for r in runs])),
        "harder_score": float(np.mean([r["harder_score"] for r in runs])),
        "harder_collision_rate": float(np.mean([r["harder_collision_rate"] for r in runs])),
        "seconds": float(np.mean([r["seconds"] for r in runs])),
        "env_steps": int(np.mean([r["env_steps"] for r in runs])),
    }


def rich_table(rows: list[dict[str, Any]], title: str) -> Table:
    table = Table(title=title)
    for col in (
        "method",
        "score (95% CI)",
        "collisions",
        "harder score",
        "harder coll.",
        "wall s",
        "env steps",
    ):
        table.add_column(col, justify="left" if col == "method" else "right")
    for r in rows:
        lo, hi = r["score_ci95"]
        table.add_row(
            r["method"],
            f"{r['score']:.3f} [{lo:.2f}, {hi:.2f}]",
            f"{r['collision_rate']:.1%}",
            f"{r['harder_score']:.3f}",
            f"{r['harder_collision_rate']:.1%}",
            f"{r['seconds']:.1f}",
            f"{r['env_steps']:,}",
        )
    return table


def run_seed(
    bm: Benchmark,
    seed: int,
    args: argparse.Namespace,
    *,
    demos: int,
    methods: set[str],
    cb: CallbackPolicy,
    console: Console,
) -> list[tuple[str, dict[str, Any]]]:
    """Every method of one seed on its demonstrations, as (row name, row); first the callback check."""
    batch = first_episodes(bm.demos(seed, demos), demos)
    data = transitions(batch, cb)
    logs = args.out / "imitation" / f"s{seed}"
    console.print(f"seed {seed}: {demos} demonstrations, {len(data)} transitions", highlight=False)
    out: list[tuple[str, dict[str, Any]]] = [("callback check", callback_check(bm, batch, seed, cb))]
    console.print(f"  callback check: {out[0][1]}", highlight=False)
    quick = args.quick
    gen = {
        "gen_steps": args.gen_steps or (2048 if quick else 1_000_000),
        "n_envs": 4 if quick else 8,
        "n_steps": 128 if quick else 512,
        "checkpoints": args.checkpoints,
    }
    for name, method in (("irldrive BC", "irldrive-bc"), *IRL_ROWS, *IMITATION):
        if method not in methods:
            continue
        t0 = time.perf_counter()
        if method == "irldrive-bc":
            row = irldrive_run(bm, BC, demos, seed, console)
        elif method in (PROJECTION, ADVERSARIAL):
            row = irldrive_run(bm, method, demos, seed, console)
        elif method == "bc":
            epochs = bm.bench.bc.epochs_for(len(data))
            row = imitation_bc(bm, data, epochs=epochs, seed=seed, cb=cb, log_dir=logs / "bc")
        else:
            fixed = method.endswith("-fixed")
            row = imitation_adversarial(
                bm,
                transitions(batch, cb, horizon=bm.config.sim.max_steps) if fixed else data,
                algo=name.split()[0],
                seed=seed,
                cb=cb,
                log_dir=logs / method,
                fixed_horizon=fixed,
                **gen,
            )
        out.append((name, row))
        console.print(
            f"  {name}: score {row['score']:.3f}, learning {row['seconds']:.1f} s "
            f"({time.perf_counter() - t0:.0f} s with scoring)",
            highlight=False,
        )
    return out


def make_benchmark(args: argparse.Namespace) -> Benchmark:
    """The `irldrive benchmark-irl` benchmark of --reward in --out/irldrive (its settings and expert)."""
    config, bench = load_config(None, args.set, quick=args.quick)
    name, reward = resolve_reward(args.reward, config.sim)
    return Benchmark(
        reward_name=name,
        reward=reward,
        config=config,
        bench=bench,
        out=args.out / "irldrive",
        expert_cache=args.expert_cache,
    )


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter
    )
    p.add_argument("--reward", default="keep_right", help="the ground-truth reward (default keep_right)")
    p.add_argument("--demos", type=int, default=None, help="demonstrations (default 90; --quick: 2)")
    p.add_argument("--seeds", type=int, default=1, help="seeds of every method (default 1)")
    p.add_argument("--first-seed", type=int, default=0, help="the first of the seeds (default 0)")
    p.add_argument(
        "--gen-steps", type=int, default=None, help="GAIL's and AIRL's env steps (default 1000000)"
    )
    p.add_argument("--checkpoints", type=int, default=20, help="scores along GAIL's and AIRL's training")
    p.add_argument(
        "--methods",
        default="irldrive-bc,projection,bc,gail,airl",
        help="rows to run (default irldrive-bc,projection,bc,gail,airl; also adversarial, gail-fixed, airl-fixed)",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default runs/imitation_peer[_quick])"
    )
    p.add_argument("--expert-cache", type=Path, default=Path("runs") / "experts", help="cached experts")
    p.add_argument(
        "--set", action="append", default=[], help="benchmark-irl config override (section.key=value)"
    )
    p.add_argument(
        "--quick", action="store_true", help="benchmark-irl --quick budgets and tiny imitation ones"
    )
    args = p.parse_args()
    args.out = args.out or Path("runs") / ("imitation_peer_quick" if args.quick else "imitation_peer")
    limit_xla_threads(requested_threads())
    torch.set_num_threads(1)
    enable_compilation_cache()
    console = Console()
    if not console.is_terminal:  # a log file: room for the table
        console = Console(width=132)
    demos = args.demos or (2 if args.quick else 90)
    gen_steps = args.gen_steps or (2048 if args.quick else 1_000_000)
    methods = {m.strip() for m in args.methods.split(",")}
    known = {"irldrive-bc", *(m for _, m in IRL_ROWS), *(m for _, m in IMITATION)}
    if not methods or methods - known:
        raise SystemExit(
            f"imitation_peer: error: --methods {args.methods!r}: expected names of {', '.join(sorted(known))}"
        )

    bm = make_benchmark(args)
    bm.start()
    bm.expert(say=lambda m: console.print(m, highlight=False))
    cb = CallbackPolicy(bm.config.sim)
    rows: dict[str, list[dict[str, Any]]] = {}
    checks = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        for name, row in run_seed(bm, seed, args, demos=demos, methods=methods, cb=cb, console=console):
            rows.setdefault(name, []).append(row)
        checks.append(rows.pop("callback check")[-1])

    table = [summary(name, runs) for name, runs in rows.items()]
    ratios = ratio_lines(rows)
    settings = f"reward {bm.reward_name}, {demos} demonstrations, seed(s) {args.first_seed}..{args.first_seed + args.seeds - 1}, GAIL/AIRL {gen_steps:,} env steps"
    console.print(rich_table(table, f"imitation peer: {settings}" + (" (--quick)" if args.quick else "")))
    for r in ratios:
        console.print(
            f"time to score {r['level']:.3f}: {r['irldrive']} {r['irldrive_seconds']:.1f} s, "
            f"{r['imitation']} {r['imitation_seconds']:.1f} s: {r['imitation']} takes {r['ratio']:.1f}x "
            f"{r['irldrive']}'s time",
            highlight=False,
        )
    payload = {
        "settings": settings,
        "quick": args.quick,
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
        "rows": table,
        "runs": rows,
        "ratios": ratios,
        "callback_check": checks,
    }
    atomic_write_text(args.out / RESULTS_FILE, json.dumps(payload, indent=1) + "\n")
    console.print(f"wrote {args.out / RESULTS_FILE}", highlight=False)


if __name__ == "__main__":
    main()
