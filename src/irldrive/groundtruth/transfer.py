"""The transfer benchmark: a reward learned in one world, a fresh policy trained on it in another.

The paper's case for IRL ("by approximating this function rather than directly learning the
state-action pairs ... one can handle new scenarios better") is tested as Fu et al. (2018, AIRL)
test theirs: learn where the demonstrations were driven, then act in a world whose dynamics changed.
Protocol, for a reward w* and test worlds (`irldrive.sim.worlds`, all sharing the feature space):

    learn        in the experiment's own world (`paper`): the expert on w*, its demonstrations and
                 every method's learning are benchmark-irl's (`benchmark.Benchmark.learn`, the runs
                 in runs/<method>-d<n>-s<seed>/), at one number of demonstrations n
    references   per world: the expert retrained there on w* (`experts.optimal_expert`, cached by
                 reward and world: score 1) and the random policy (score 0), on eval.episodes
                 held-out roads of that world (eval.seed)
    policies     bc           behaviour cloning's network as it is: it has no reward to retrain on
                 <irl>        a fresh DQN trained in the world on the method's learned reward (unit
                              norm): the RL step's DQN for irl.iterations x irl.rl_iterations
                              iterations in one session (dqn.seed + s), the same for every method;
                              a method without one learned reward (MWAL's mixture) has no such row
                 <irl> loop   the IRL loop's own final policy, unretrained (what retraining buys)
                 true_reward  the same DQN trained on w* itself in the world: the RL step's ceiling
    epic         a learned reward against w* over the pooled states of the world's expert's, the
                 random policy's and that row's policy's first batch of held-out episodes

Files under `out`:

    transfer.json                      the settings: another call with other settings is refused
    benchmark.json, runs/<method>-d<n>-s<seed>/
                                       the learning in `paper`, benchmark-irl's own files: an `out`
                                       holding a benchmark-irl of the same settings lends its runs
    benchmark.log                      every message of the experts, the loops and the retraining
    worlds/<world>/<cell>/             result.json (written last: a cell holding it is skipped),
                                       episode.npz (its first held-out episode, for figures), rl/
                                       (a retrained DQN's session; a killed one resumes)
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from irldrive.eval.epic import coverage_states, reward_epic
from irldrive.eval.evaluation import Evaluation
from irldrive.eval.rollouts import Agent, Mixture
from irldrive.experiment import ExperimentConfig
from irldrive.groundtruth import experts
from irldrive.groundtruth.benchmark import (
    BC,
    TRUE_REWARD,
    Benchmark,
    Learned,
    RunKey,
    check_settings,
    finite,
    mean_or_none,
    read_result,
)
from irldrive.groundtruth.experts import expert_dir
from irldrive.groundtruth.score import Reference, mean_ci95, score
from irldrive.groundtruth.settings import BenchmarkConfig
from irldrive.io import atomic_write_text
from irldrive.irl.loop import irl_method, rl_step_dqn
from irldrive.rewards import StateReward
from irldrive.rl.checkpoint import load_q_network
from irldrive.rl.config import DQNConfig
from irldrive.rl.network import QNetwork
from irldrive.rl.session import train
from irldrive.runfiles import CHECKPOINT_DIR, CHECKPOINT_FILE, Q_NETWORK_FILE
from irldrive.sim.worlds import World

AS_LEARNED = "as_learned"
"""Behaviour cloning's policy, driven in the test world as it was learned."""
RETRAINED = "retrained"
"""A fresh DQN trained in the test world on a reward (a method's learned one, or w*)."""
LOOP = "loop"
"""The IRL loop's own final policy, learned in `paper` and driven unretrained."""
POLICIES = (AS_LEARNED, RETRAINED, LOOP)

SETTINGS_FILE = "transfer.json"
RESULT_FILE = "result.json"
EPISODE_FILE = "episode.npz"


class Cell(NamedTuple):
    """One cell of the grid: a method's policy of one seed in one world."""

    method: str
    policy: str
    world: str
    seed: int

    @property
    def name(self) -> str:
        """`<method>[-loop]-s<seed>`, the cell's folder under worlds/<world>/."""
        return f"{self.method}{'-loop' if self.policy == LOOP else ''}-s{self.seed}"


def policies_of(method: str, config: ExperimentConfig) -> tuple[str, ...]:
    """The rows a method has: BC its own policy; the reference its retrained DQN; an IRL method its
    retrained DQN (when its final policy has one reward) and its loop's policy."""
    if method == BC:
        return (AS_LEARNED,)
    if method == TRUE_REWARD:
        return (RETRAINED,)
    method_config = replace(config, irl=replace(config.irl, method=method))
    single = irl_method(method_config).has_single_reward(config.irl.final_policy)
    return (RETRAINED, LOOP) if single else (LOOP,)


def plan(methods: Sequence[str], worlds: Sequence[World], seeds: int, config: ExperimentConfig) -> list[Cell]:
    """Every cell, seed by seed and world by world (a killed benchmark has finished whole seeds first;
    one world's compiled programs serve its cells in a row)."""
    return [
        Cell(m, p, w.name, s)
        for s in range(seeds)
        for w in worlds
        for m in methods
        for p in policies_of(m, config)
    ]


def retrain_dqn(config: ExperimentConfig, seed: int) -> DQNConfig:
    """The DQN every retrained row gets: the IRL step's for the loop's whole RL budget (irl.iterations
    x irl.rl_iterations iterations in one session), seed dqn.seed + seed, as benchmark-irl's
    true_reward reference."""
    step = rl_step_dqn(config)
    return replace(step, seed=step.seed + seed, total_steps=config.irl.iterations * step.total_steps)


class Transfer:
    """A transfer benchmark in its output folder: the learning in `paper`, the worlds' references,
    and the cells."""

    def __init__(
        self,
        *,
        reward_name: str,
        reward: StateReward | np.ndarray,
        config: ExperimentConfig,
        bench: BenchmarkConfig,
        worlds: Sequence[World],
        demos: int,
        out: Path,
        expert_cache: Path,
    ) -> None:
        self.source = Benchmark(
            reward_name=reward_name,
            reward=reward,
            config=config,
            bench=bench,
            out=out,
            expert_cache=expert_cache,
        )
        self.reward_name, self.reward = reward_name, self.source.reward
        self.config, self.bench, self.out = config, bench, Path(out)
        self.worlds = {w.name: w for w in worlds}
        self.demos = demos
        self.spec: dict[str, Any] = {**self.source.spec, "worlds": tuple(worlds), "demos": demos}
        """The arguments that make this benchmark again in another process (absolute paths)."""
        self._experts: dict[str, QNetwork] = {}
        self._references: dict[str, Reference] = {}
        self._learned: dict[tuple[str, int], Learned] = {}

    def settings(self) -> dict[str, Any]:
        """What the results depend on (apart from the methods and seeds), as JSON-ready data."""
        data = {
            "demos": self.demos,
            "worlds": {name: w.params.to_dict() for name, w in self.worlds.items()},
            "source": self.source.settings(),
        }
        return json.loads(json.dumps(data))

    def start(self) -> None:
        """Refuse an --out that holds a transfer benchmark, or a benchmark-irl whose learning runs this
        one would reuse, of other settings; else record these."""
        self.source.check_out()
        path = self.out / SETTINGS_FILE
        check_settings(path, self.settings(), what="a transfer benchmark")
        self.source.start()
        atomic_write_text(path, json.dumps(self.settings(), indent=1) + "\n")

    def log(self, message: str) -> None:
        self.source.log(message)

    def expert(
        self, world: str, *, progress: bool = False, say: Callable[[str], None] | None = None
    ) -> QNetwork:
        """The expert retrained on w* in `world` (cached on disk by reward and world)."""

        def log(message: str) -> None:
            self.log(f"{world}: {message}")
            if say is not None:
                say(f"{world}: {message}")

        if world not in self._experts:
            self._experts[world] = experts.optimal_expert(
                self.reward,
                self.worlds[world].params,
                self.bench.expert,
                self.source.expert_cache,
                selection=self.bench.expert_selection,
                progress=progress,
                log=log,
            )
        return self._experts[world]

    def expert_seconds(self, world: str) -> float | None:
        """Wall time (s) the cached expert of `world` took to train (its sessions' sum), if recorded."""
        folder = expert_dir(
            self.source.expert_cache,
            self.reward,
            self.worlds[world].params,
            self.bench.expert,
            self.bench.expert_selection,
        )
        try:
            return float(sum(json.loads((folder / "expert.json").read_text())["session_seconds"]))
        except (OSError, ValueError, KeyError):
            return None

    def reference(self, world: str) -> Reference:
        """The world's expert and the random policy on the world's held-out roads."""
        if world not in self._references:
            self._references[world] = self.source.reference_on(self.expert(world), self.worlds[world].params)
        return self._references[world]

    def reference_summary(self) -> dict[str, dict[str, Any]]:
        """Per world: its settings, the expert's and the random policy's mean return and collision
        rate, and the expert's training time."""
        out = {}
        for name, world in self.worlds.items():
            ref = self.reference(name)
            out[name] = {
                "world": world.describe(),
                "expert_return": ref.j_expert,
                "random_return": ref.j_random,
                "expert_collision_rate": ref.expert.collision_rate,
                "random_collision_rate": ref.random.collision_rate,
                "expert_seconds": self.expert_seconds(name),
            }
        return out

    def learned(self, method: str, seed: int, say: Callable[[str], None]) -> Learned:
        """What `method` learned in `paper` from seed `seed`'s first `demos` demonstrations (learned,
        or read back from its run folder, once per call)."""
        if (method, seed) not in self._learned:
            key = RunKey(method, self.demos, seed)
            batch = self.source.demos(seed, self.demos)
            self._learned[method, seed] = self.source.learn(key, batch, say)
        return self._learned[method, seed]

    def cell_dir(self, cell: Cell) -> Path:
        return self.out / "worlds" / cell.world / cell.name

    def load_result(self, cell: Cell) -> dict[str, Any] | None:
        """The stored result of a finished cell, or None."""
        return read_result(self.cell_dir(cell) / RESULT_FILE)

    def run(self, cell: Cell, *, say: Callable[[str], None]) -> dict[str, Any]:
        """Learn (or read back), retrain where the cell asks, score and store one cell."""
        done = self.load_result(cell)
        if done is not None:
            return done
        ref = self.reference(cell.world)
        reward: StateReward | None = None
        extra: dict[str, Any] = {}
        if cell.method == TRUE_REWARD:
            agent: Agent | Mixture
            truth = experts.training_reward(self.reward, self.worlds[cell.world].params)
            agent, seconds = self._retrain(cell, truth, say)
            extra["retrain_seconds"] = seconds
        else:
            learned = self.learned(cell.method, cell.seed, say)
            reward = learned.reward
            agent, seconds = learned.agent, learned.seconds
            if cell.policy == RETRAINED:
                if reward is None:
                    raise ValueError(f"{cell}: the method learned no single reward to retrain on")
                agent, retrain_seconds = self._retrain(cell, reward, say)
                seconds += retrain_seconds
                extra["retrain_seconds"] = retrain_seconds
        evaluation = self.source.evaluate_on(agent, self.worlds[cell.world].params)
        sc = score(evaluation, ref)
        epic = None
        if reward is not None:
            states = coverage_states([ref.expert.first_batch, ref.random.first_batch, evaluation.first_batch])
            epic = reward_epic(reward, self.reward, states)
        result: dict[str, Any] = {
            "method": cell.method,
            "policy": cell.policy,
            "world": cell.world,
            "demos": 0 if cell.method == TRUE_REWARD else self.demos,
            "seed": cell.seed,
            "score": sc.score,
            "score_ci95_scenarios": list(sc.ci95),
            "return": sc.j_agent,
            "collision_rate": sc.collision_rate,
            "collisions_by_kind": evaluation.metrics["collisions_by_kind"],
            "feature_gap": sc.feature_gap,
            "epic": epic,
            "seconds": seconds,
            **extra,
        }
        folder = self.cell_dir(cell)
        save_episode(folder / EPISODE_FILE, evaluation)
        atomic_write_text(folder / RESULT_FILE, json.dumps(finite(result), indent=1) + "\n")
        return result

    def _retrain(self, cell: Cell, reward: StateReward, say: Callable[[str], None]) -> tuple[QNetwork, float]:
        """A fresh DQN on `reward` (as the RL step saw it: a linear one of unit norm) in the cell's world (read back when trained before; a killed session
        resumes from its checkpoint); (network, wall seconds of this call's training)."""
        rl_dir = self.cell_dir(cell) / "rl"
        if (rl_dir / Q_NETWORK_FILE).exists():
            return load_q_network(rl_dir / Q_NETWORK_FILE)[0], 0.0
        dqn = retrain_dqn(self.config, cell.seed)
        say(f"{cell.world}/{cell.name}: a DQN on the reward for {dqn.total_steps:,} env steps")
        killed = (rl_dir / CHECKPOINT_DIR / CHECKPOINT_FILE).exists()
        t0 = time.perf_counter()
        result = train(
            dqn,
            reward,
            self.worlds[cell.world].params,
            out_dir=rl_dir,
            resume=killed,
        )
        seconds = time.perf_counter() - t0
        self.log(f"{cell.world}/{cell.name}: retrained in {seconds:.1f} s")
        # The replay makes the checkpoint large; the finished network is all a later call needs.
        shutil.rmtree(rl_dir / CHECKPOINT_DIR, ignore_errors=True)
        return result.q_network, seconds


def train_world_expert(spec: dict[str, Any], world: str | None) -> None:
    """A Ray task (`irldrive.groundtruth.ray_grid`): the expert of `world` (None: of `paper`, whose
    demonstrations every method learns from), trained and cached."""
    tb = Transfer(**spec)
    if world is None:
        tb.source.expert()
    else:
        tb.expert(world)


def learn_one(spec: dict[str, Any], method: str, seed: int) -> None:
    """A Ray task: what `method` learns in `paper` from seed `seed` (its run folder, which every
    world's cells of that seed read back)."""
    Transfer(**spec).learned(method, seed, say=lambda _message: None)


def run_cell(spec: dict[str, Any], cell: Cell) -> dict[str, Any]:
    """A Ray task: one cell (`Transfer.run`), its messages to the log only."""
    return Transfer(**spec).run(cell, say=lambda _message: None)


def save_episode(path: Path, evaluation: Evaluation) -> None:
    """The first held-out episode of an evaluation (the main component's), for the path figures:
    ego (T+1, 3) x, y, heading up to its end, the other cars' (n, 2) positions at the start, and
    whether it ended in a collision."""
    batch = evaluation.first_batch
    n = int(np.asarray(batch.length)[0]) + 1
    active = np.asarray(batch.car_active)[0, 0]
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as fh:
        np.savez(
            fh,
            ego=np.asarray(batch.ego)[0, :n],
            cars=np.asarray(batch.cars)[0, 0, active, :2],
            collision=np.asarray(batch.collision)[0],
        )


def load_episode(path: Path) -> dict[str, np.ndarray]:
    """What `save_episode` wrote."""
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def aggregate(
    results: Sequence[dict[str, Any]], methods: Sequence[str], worlds: Sequence[str]
) -> list[dict[str, Any]]:
    """One row per method, policy and world over the seeds that finished: the mean score with its 95%
    Student-t interval over seeds ([lo, hi]; None for one seed), the mean collision rate, feature gap,
    EPIC distance (None without a learned reward) and seconds."""
    rows = []
    for world in worlds:
        for method in methods:
            for policy in POLICIES:
                cell = [
                    r for r in results if (r["method"], r["policy"], r["world"]) == (method, policy, world)
                ]
                if not cell:
                    continue
                m, half = mean_ci95([r["score"] for r in cell])
                rows.append(
                    finite(
                        {
                            "method": method,
                            "policy": policy,
                            "world": world,
                            "demos": cell[0]["demos"],
                            "seeds": len(cell),
                            "score": m,
                            "score_ci95": None if math.isnan(half) else [m - half, m + half],
                            "collision_rate": mean_or_none([r["collision_rate"] for r in cell]),
                            "feature_gap": mean_or_none([r["feature_gap"] for r in cell]),
                            "epic": mean_or_none([r["epic"] for r in cell]),
                            "seconds": mean_or_none([r["seconds"] for r in cell]),
                        }
                    )
                )
    return rows
