"""The ground-truth IRL benchmark: each method x number of demonstrations x seed, scored against w*.

Protocol, for a reward w* (`catalog.resolve_reward`):

    expert      `experts.optimal_expert`: a DQN trained on w* (cached on disk, resumable)
    seed s      demonstrations: the expert's greedy policy on random roads drawn from demos.seed + s
                (`demonstrations`); the first n of them are the data of every method at n
                demonstrations (nested sets, so a larger n only adds data)
    learn       bc: `baselines.bc.train_bc` on their (phi, action) pairs; every IRL method of the
                registry (`irl.methods`): `irl.loop.run_irl` with mu_E of the n demonstrations,
                irl.seed + s, dqn.seed + s
    reference   true_reward: no demonstrations (demos = 0, once per seed): the IRL step's DQN trained
                on w* itself for the IRL loop's whole RL budget (irl.iterations x irl.rl_iterations
                iterations, one session, dqn.seed + s). What an IRL method could reach if it recovered
                w* exactly: the line between "IRL did not find the reward" and "the RL step is short"
    score       the learned policy (for IRL the loop's `final_choice`: one network or a mixture) on
                eval.episodes held-out scenarios (eval.seed) of the normal traffic and of
                `irldrive.sim.dense_traffic.harder_traffic`, each against the expert and the random policy on the same
                scenarios (`score.score`): score, collision rate, feature gap ||mu_E - mu_A||
    epic        an IRL method's learned reward (the reward its final policy was trained on) against w*:
                `eval.epic` over the pooled states of the expert's, the random policy's and this
                run's policy's held-out episodes in the normal traffic (each one's first evaluation
                batch); None where the final policy is a mixture (MWAL), for BC and for the reference

Seconds are the wall time of learning (IRL: the sum of its iterations' times; first runs include JIT
compilation). Files under `out`:

    benchmark.json                 the reward, the resolved configs: a second call with other settings
                                   is refused, the same settings continue the benchmark
    benchmark.log                  every message of the expert's training and the IRL loops
    runs/<method>-d<n>-s<seed>/    result.json (written last: a run holding it is skipped), irl/ (the
                                   IRL loop's run directory; a killed loop continues from it)
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from irldrive.baselines.bc import train_bc
from irldrive.config import to_dict
from irldrive.data.feature_expectations import feature_expectations_from_batch
from irldrive.data.trajectories import Trajectories
from irldrive.data.visits import visits_from_batch
from irldrive.errors import UserError
from irldrive.eval.epic import coverage_states, reward_epic
from irldrive.eval.evaluation import Evaluation, evaluate
from irldrive.eval.rollouts import Agent, Mixture, rollout_greedy
from irldrive.experiment import ExperimentConfig, experiment_to_dict
from irldrive.groundtruth import experts
from irldrive.groundtruth.experts import expert_key
from irldrive.groundtruth.nonlinear import linear_fit
from irldrive.groundtruth.score import Reference, mean_ci95, reference, score
from irldrive.groundtruth.settings import BenchmarkConfig
from irldrive.io import atomic_write_text
from irldrive.irl.final_agent import loop_agent
from irldrive.irl.loop import final_choice, irl_method, rl_step_dqn, run_irl
from irldrive.irl.methods import method_names
from irldrive.rewards import LinearReward, StateReward, as_reward, reward_vector
from irldrive.rl.network import QNetwork
from irldrive.rl.session import train
from irldrive.runfiles import CHECKPOINT_DIR, CHECKPOINT_FILE, irl_dir
from irldrive.sim.dense_traffic import harder_traffic
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch
from irldrive.sim.scenarios import random_scenarios

BC = "bc"
"""Behaviour cloning: the baseline that learns without a reward."""
TRUE_REWARD = "true_reward"
"""The reference that learns from w* instead of demonstrations (its rows have demos = 0)."""
METHODS = (BC, *method_names(), TRUE_REWARD)
"""Every method, in the order tables list them: the two of the benchmark's own and every registered
IRL method between them."""
TRAFFIC = ("normal", "harder")
"""The held-out traffic settings: the demonstrations' own, and `irldrive.sim.dense_traffic.harder_traffic`."""
SETTINGS_FILE = "benchmark.json"
RESULT_FILE = "result.json"
LOG_FILE = "benchmark.log"


class Learned(NamedTuple):
    """What one run learned."""

    agent: Agent | Mixture
    """The policy the run is scored by."""
    seconds: float
    """Wall time of learning (s)."""
    reward: StateReward | None
    """The learned reward its policy was trained on (a linear method's: unit w·phi); None without a
    single one (BC, a mixture, the true-reward reference)."""
    extra: dict[str, Any]
    """Method-specific entries of result.json."""


class RunKey(NamedTuple):
    """One cell of the grid."""

    method: str
    demos: int
    seed: int

    @property
    def name(self) -> str:
        return f"{self.method}-d{self.demos}-s{self.seed}"


def demo_counts(method: str, demos: Sequence[int]) -> tuple[int, ...]:
    """The numbers of demonstrations a method runs at: `demos`, or (0,) for the true-reward reference."""
    return (0,) if method == TRUE_REWARD else tuple(demos)


def plan(methods: Sequence[str], demos: Sequence[int], seeds: int) -> list[RunKey]:
    """Every run, seed by seed (a killed benchmark has finished whole seeds first)."""
    return [
        RunKey(m, n, s)
        for s in range(seeds)
        for n in sorted({0, *demos})
        for m in methods
        if n in demo_counts(m, demos)
    ]


DEMO_BLOCK = 16
"""Demonstrations are rolled out in blocks of this many roads, block b from fold_in(key(seed), b), so
the first n episodes of a seed are the same whatever the largest number asked for (a benchmark
continued with more demonstrations stays consistent); one compilation serves every block."""


def demonstrations(expert: QNetwork, params: SimParams, *, episodes: int, seed: int) -> EpisodeBatch:
    """The expert's greedy episodes on the first `episodes` random roads of `seed` (numpy arrays)."""
    blocks = []
    for b in range(math.ceil(episodes / DEMO_BLOCK)):
        k_init, k_run = jax.random.split(jax.random.fold_in(jax.random.key(seed), b))
        initial = random_scenarios(k_init, DEMO_BLOCK, params)
        blocks.append(jax.tree.map(np.asarray, rollout_greedy(expert, k_run, initial, params)))
    batch: EpisodeBatch = jax.tree.map(lambda *parts: np.concatenate(parts), *blocks)
    return first_episodes(batch, episodes)


def first_episodes(batch: EpisodeBatch, n: int) -> EpisodeBatch:
    """The first n episodes of a batch."""
    return jax.tree.map(lambda a: a[:n], batch)


class Benchmark:
    """A benchmark in its output folder: the settings, the expert, the references, and the runs."""

    def __init__(
        self,
        *,
        reward_name: str,
        reward: StateReward | np.ndarray,
        config: ExperimentConfig,
        bench: BenchmarkConfig,
        out: Path,
        expert_cache: Path,
    ) -> None:
        self.reward_name = reward_name
        self.reward = as_reward(reward, config.sim, source=f"reward {reward_name}")
        """r*, the ground truth."""
        self.config, self.bench, self.out = config, bench, Path(out)
        self.expert_cache = Path(expert_cache)
        self.spec: dict[str, Any] = {
            "reward_name": reward_name,
            # numpy leaves: unpickling the spec in a Ray worker must not start JAX before the task
            # has limited XLA to one core (`ray_grid`), or its numbers differ from a run without Ray
            "reward": jax.tree.map(np.asarray, self.reward),
            "config": config,
            "bench": bench,
            "out": self.out.resolve(),
            "expert_cache": self.expert_cache.resolve(),
        }
        """The arguments that make this benchmark again in another process (absolute paths: a Ray
        worker starts in another directory)."""
        self.params = {"normal": config.sim, "harder": harder_traffic(config.sim)}
        self._expert: QNetwork | None = None
        self._references: dict[str, Reference] = {}
        self._demos: dict[int, EpisodeBatch] = {}

    def settings(self) -> dict[str, Any]:
        """What the results depend on (apart from the grid), as JSON-ready data."""
        key = expert_key(self.reward, self.config.sim, self.bench.expert, self.bench.expert_selection)
        data = {
            "reward": self.reward_name,
            "weights": [float(v) for v in reward_vector(self.reward)],
            "reward_kind": type(self.reward).__name__,
            "expert": key,
            "config": experiment_to_dict(self.config),
            "benchmark": to_dict(self.bench),
        }
        return json.loads(json.dumps(data))

    def check_out(self) -> None:
        """Refuse an --out that holds a benchmark with other settings (before any training)."""
        check_settings(self.out / SETTINGS_FILE, self.settings(), what="a benchmark")

    def start(self) -> None:
        self.check_out()
        atomic_write_text(self.out / SETTINGS_FILE, json.dumps(self.settings(), indent=1) + "\n")

    def log(self, message: str) -> None:
        with (self.out / LOG_FILE).open("a") as fh:
            fh.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} {message}\n")

    def expert(self, *, progress: bool = False, say: Callable[[str], None] | None = None) -> QNetwork:
        """The optimal expert for w* (trained and cached on the first call); its messages go to the
        log and to `say`."""

        def log(message: str) -> None:
            self.log(message)
            if say is not None:
                say(message)

        if self._expert is None:
            self._expert = experts.optimal_expert(
                self.reward,
                self.config.sim,
                self.bench.expert,
                self.expert_cache,
                selection=self.bench.expert_selection,
                progress=progress,
                log=log,
            )
        return self._expert

    def evaluate_on(self, agent: Agent | Mixture, params: SimParams) -> Evaluation:
        """An agent on the held-out roads (eval.episodes of eval.seed) of simulator settings `params`."""
        cfg = self.config
        return evaluate(agent, params, episodes=cfg.eval.episodes, seed=cfg.eval.seed, gamma=cfg.dqn.gamma)

    def reference_on(self, expert: QNetwork, params: SimParams) -> Reference:
        """An expert for w* and the random policy on the held-out roads of `params` (`score.reference`)."""
        cfg = self.config
        return reference(
            expert, self.reward, params, episodes=cfg.eval.episodes, seed=cfg.eval.seed, gamma=cfg.dqn.gamma
        )

    def reference(self, traffic: str) -> Reference:
        """The expert and the random policy on the held-out scenarios of a traffic setting."""
        if traffic not in self._references:
            self._references[traffic] = self.reference_on(self.expert(), self.params[traffic])
        return self._references[traffic]

    def linear_fit_epic(self) -> float:
        """The linear methods' ceiling on r*: the EPIC distance from r* of its best linear fit
        (`nonlinear.linear_fit` over every state the expert visits on the held-out roads), over the
        expert's and the random policy's first batches (0 for a linear r*)."""
        ref = self.reference("normal")
        visited = np.concatenate([bins[valid] for _, bins, valid in ref.expert.visits])
        fit = linear_fit(self.reward, visited, self.config.sim.n_bins)
        return reward_epic(
            fit, self.reward, coverage_states([ref.expert.first_batch, ref.random.first_batch])
        )

    def reference_summary(self) -> dict[str, dict[str, float]]:
        """Per traffic setting: the expert's and the random policy's mean return and collision rate;
        for a nonlinear r* also the EPIC distance of its best linear fit (`linear_fit_epic`)."""
        out: dict[str, dict[str, float]] = {}
        for traffic in TRAFFIC:
            ref = self.reference(traffic)
            out[traffic] = {
                "expert_return": ref.j_expert,
                "random_return": ref.j_random,
                "expert_collision_rate": ref.expert.collision_rate,
                "random_collision_rate": ref.random.collision_rate,
                "expert_episode_length": float(ref.expert.lengths.mean()),
            }
        if not isinstance(self.reward, LinearReward):
            out["normal"]["linear_fit_epic"] = self.linear_fit_epic()
        return out

    def demos(self, seed: int, episodes: int) -> EpisodeBatch:
        """The first `episodes` demonstrations of seed s (rolled out once per benchmark and seed for
        the largest number of demonstrations; runs take their first n)."""
        if seed not in self._demos or self._demos[seed].length.shape[0] < episodes:
            self._demos[seed] = demonstrations(
                self.expert(), self.config.sim, episodes=episodes, seed=self.config.demos.seed + seed
            )
        return first_episodes(self._demos[seed], episodes)

    def run_dir(self, key: RunKey) -> Path:
        return self.out / "runs" / key.name

    def load_result(self, key: RunKey) -> dict[str, Any] | None:
        """The stored result of a finished run, or None."""
        return read_result(self.run_dir(key) / RESULT_FILE)

    def run(self, key: RunKey, *, max_demos: int, say: Callable[[str], None]) -> dict[str, Any]:
        """Learn, score and store one run (or read it back when it has finished before)."""
        done = self.load_result(key)
        if done is not None:
            return done
        batch = first_episodes(self.demos(key.seed, max_demos), key.demos)
        learned = self.learn(key, batch, say)
        result: dict[str, Any] = {
            "method": key.method,
            "demos": key.demos,
            "seed": key.seed,
            "seconds": learned.seconds,
            "demo_states": int(np.asarray(batch.length).sum() + key.demos),
            "demo_collisions": int(np.asarray(batch.collision).sum()),
            **learned.extra,
        }
        for traffic in TRAFFIC:
            evaluation = self.evaluate_on(learned.agent, self.params[traffic])
            if traffic == "normal":
                result["epic"] = self.epic(learned.reward, evaluation)
            sc = score(evaluation, self.reference(traffic))
            result[traffic] = {
                "score": sc.score,
                "score_ci95_scenarios": list(sc.ci95),
                "return": sc.j_agent,
                "collision_rate": sc.collision_rate,
                "feature_gap": sc.feature_gap,
            }
        atomic_write_text(self.run_dir(key) / RESULT_FILE, json.dumps(finite(result), indent=1) + "\n")
        return result

    def epic(self, reward: StateReward | None, own: Evaluation) -> float | None:
        """EPIC distance of a learned reward from r* over the pooled states of the expert's, the random
        policy's and `own`'s first batch of held-out episodes in the normal traffic (None: no reward)."""
        if reward is None:
            return None
        ref = self.reference("normal")
        states = coverage_states([ref.expert.first_batch, ref.random.first_batch, own.first_batch])
        return reward_epic(reward, self.reward, states)

    def learn(self, key: RunKey, batch: EpisodeBatch, say: Callable[[str], None]) -> Learned:
        """Learn one run's policy from its demonstrations `batch` (IRL: continuing or reading back
        the loop in the run's folder; BC: trained afresh, deterministic under its seed)."""
        cfg, params = self.config, self.config.sim
        if key.method == BC:
            source = {"expert": "dqn", "reward": self.reward_name}
            demos = Trajectories.from_episode_batch(batch, params, source, self.config.demos.seed + key.seed)
            pairs = int((demos.actions >= 0).sum())
            bc = self.bench.bc
            t0 = time.perf_counter()
            net = train_bc(
                demos,
                params,
                epochs=bc.epochs_for(pairs),
                seed=cfg.dqn.seed + key.seed,
                hidden=cfg.dqn.hidden,
                batch_size=bc.batch_size,
                learning_rate=bc.learning_rate,
            )
            jax.block_until_ready(net)
            return Learned(net, time.perf_counter() - t0, None, {})
        if key.method == TRUE_REWARD:
            iterations = cfg.irl.iterations * cfg.irl.rl_iterations
            step = rl_step_dqn(cfg)  # one RL step of the loop; the reference gets all of them in one
            dqn = replace(step, seed=step.seed + key.seed, total_steps=cfg.irl.iterations * step.total_steps)
            say(f"DQN on w* for {iterations} iterations ({dqn.total_steps:,} env steps)")
            rl_dir = self.run_dir(key) / "rl"
            killed = (rl_dir / CHECKPOINT_DIR / CHECKPOINT_FILE).exists()  # continue where it stopped
            result = train(dqn, self.reward, params, out_dir=rl_dir, resume=killed)
            self.log(f"{key.name}: trained in {result.seconds:.1f} s")
            return Learned(result.q_network, result.seconds, None, {"env_steps": dqn.total_steps})
        mu_e, _ = feature_expectations_from_batch(batch, gamma=cfg.dqn.gamma, n_bins=params.n_bins)
        method: Any = key.method  # a registered name (parse_methods checked it)
        irl_config = replace(
            cfg,
            irl=replace(cfg.irl, method=method, seed=cfg.irl.seed + key.seed),
            dqn=replace(cfg.dqn, seed=cfg.dqn.seed + key.seed),
        )
        loop_dir = irl_dir(self.run_dir(key))

        def log(message: str) -> None:
            self.log(f"{key.name}: {message}")
            say(message)

        # resume=True also starts a fresh loop: it continues only a run whose state file exists.
        method_of = irl_method(irl_config)
        history = run_irl(
            irl_config,
            np.asarray(mu_e, np.float64),
            loop_dir,
            expert_visits=visits_from_batch(batch, gamma=cfg.dqn.gamma) if method_of.uses_states else None,
            resume=True,
            progress=False,
            log=log,
        )
        choice = final_choice(irl_config, history)
        parts = loop_agent(irl_config, history, self.run_dir(key))
        agent: Agent | Mixture = parts[0][0] if len(parts) == 1 else parts
        # One policy pi(i), i >= 1, was trained on w(i) = ws[i - 1]; pi(0) and a mixture have no one reward.
        (only, _), *rest = choice.items()
        reward = None if rest or only == 0 else method_of.reward(history.ws[only - 1])
        extra = {
            "iterations": history.done,
            "t": history.ts[-1],
            "final_policy": {str(i): p for i, p in sorted(choice.items())},
        }
        return Learned(agent, float(sum(history.seconds)), reward, extra)


def read_result(path: Path) -> dict[str, Any] | None:
    """A finished run's result.json (written last), or None where there is none; UserError if it
    cannot be read."""
    if not path.exists():
        return None
    try:
        return dict(json.loads(path.read_text()))
    except (OSError, ValueError) as e:
        raise UserError(f"{path}: not readable ({e}); delete it to run it again") from None


def check_settings(path: Path, settings: dict[str, Any], *, what: str) -> None:
    """UserError (before any training) if `path` holds settings other than `settings`, naming `what`
    the folder holds ("a benchmark"); nothing if it does not exist yet."""
    if not path.exists():
        return
    try:
        stored = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise UserError(f"{path}: not readable ({e}); delete it or choose another --out") from None
    if stored != settings:
        raise UserError(f"{path.parent} holds {what} with other settings ({path}); choose another --out")


def train_expert(spec: dict[str, Any]) -> None:
    """A Ray task (`irldrive.groundtruth.ray_grid`): the benchmark's expert, trained and cached."""
    Benchmark(**spec).expert()


def run_one(spec: dict[str, Any], key: RunKey, max_demos: int) -> dict[str, Any]:
    """A Ray task: one run of the benchmark (`Benchmark.run`), its messages to the log only."""
    return Benchmark(**spec).run(key, max_demos=max_demos, say=lambda _message: None)


def finite(value: Any) -> Any:
    """NaN and infinities as None, recursively (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def mean_or_none(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def aggregate(
    results: Sequence[dict[str, Any]], methods: Sequence[str], demos: Sequence[int]
) -> list[dict[str, Any]]:
    """One row per method and number of demonstrations, over the seeds that finished: the mean score
    with its 95% Student-t interval over seeds ([lo, hi]; None for a single seed), the mean collision
    rate, feature gap and seconds; the harder traffic's under `harder_*`; the mean EPIC distance of the
    learned rewards from w* (None where no run has one)."""
    rows = []
    for method in methods:
        for n in demo_counts(method, demos):
            cell = [r for r in results if r["method"] == method and r["demos"] == n]
            if not cell:
                continue
            row: dict[str, Any] = {"method": method, "demos": n, "seeds": len(cell)}
            for traffic in TRAFFIC:
                prefix = "" if traffic == "normal" else f"{traffic}_"
                scores = [r[traffic]["score"] for r in cell]
                mean, half = mean_ci95(scores)
                row[f"{prefix}score"] = mean
                row[f"{prefix}score_ci95"] = None if math.isnan(half) else [mean - half, mean + half]
                row[f"{prefix}collision_rate"] = mean_or_none([r[traffic]["collision_rate"] for r in cell])
                row[f"{prefix}feature_gap"] = mean_or_none([r[traffic]["feature_gap"] for r in cell])
            row["epic"] = mean_or_none([r.get("epic") for r in cell])  # runs stored before EPIC lack it
            row["seconds"] = mean_or_none([r["seconds"] for r in cell])
            rows.append(finite(row))
    return rows
