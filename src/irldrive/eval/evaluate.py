"""`evaluate`: the final policy of an IRL run and the expert on held-out seeded scenarios, side by side.

Both drive the same `eval.episodes` random initial roads (seed `eval.seed`, distinct from the demos'
and the loop's) with the same traffic stream. A mixed final policy (irl.final_policy = "mixture") is
evaluated exactly by linearity: every component drives all scenarios and each figure is the
lambda-weighted mean of the components' figures. With `final.retrain` the agent is the DQN trained on
the final weights (`irldrive.irl.final_agent`) and the loop's own final policy is evaluated beside it
(`loop_agent`).

`value_under_own_reward` asks who drives better by the agent's own objective: w(i)·mu on these
scenarios for agent, loop policy and expert, where w(i) (unit norm, unshifted) is the reward the agent
and the loop's final policy were trained on and mu is (1 - gamma)-normalised, so a difference of
values is (1 - gamma) times the difference of their discounted returns under that reward
(`irldrive.data.feature_expectations`); `value_gap_to_expert_stderr` is the standard error of a
policy's mean difference from the expert's, episode by episode (the same roads). The expert never
crashes; an expert clearly ahead (by more than two standard errors, as the report reads it) by the
agent's own reward says the RL step did not find that reward's best policy, an agent clearly ahead
says the reward pays for the agent's way of driving, crashes and all. Absent for a mixture (its
components had different rewards).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import jax
import numpy as np

from irldrive.data.feature_expectations import batch_episode_feature_sums
from irldrive.errors import UserError
from irldrive.eval.figures import COLLISIONS_FIGURE, write_collisions_figure
from irldrive.eval.metrics import collision_rate, lane_keeping, lateral_jerk
from irldrive.eval.table1 import gap_table, paper_table1, table1_cells, table1_csv, table1_markdown
from irldrive.experiment import ExperimentConfig, load_experiment
from irldrive.experts.scripted import scripted_policy
from irldrive.io import atomic_write_text
from irldrive.irl.final_agent import Agent, final_agent, loop_agent, own_reward
from irldrive.irl.loop import STATE_FILE, IRLHistory, final_choice
from irldrive.rl.policy import rollout_greedy
from irldrive.run_dirs import CONFIG_FILE, irl_dir
from irldrive.sim.collision_kinds import batch_collision_kinds
from irldrive.sim.collision_sight import StruckCarViews, sight_of, struck_car_views
from irldrive.sim.rollout import EpisodeBatch, rollout_episodes
from irldrive.sim.scenarios import SCENARIO_NAMES, fixed_scenario, random_scenarios, stack_states
from irldrive.sim.state import SimState

EVALUATION_FILE = "evaluation.json"


@dataclasses.dataclass(frozen=True)
class RunData:
    """A finished IRL run read back from its directory."""

    out: Path
    config: ExperimentConfig
    history: IRLHistory


def load_run(out: Path) -> RunData:
    """Read runs/<name>: its resolved config.toml and irl/irl_state.npz."""
    out = Path(out)
    if not out.is_dir():
        raise UserError(f"{out}: no such run directory")
    config = load_experiment(out / CONFIG_FILE)
    state = irl_dir(out) / STATE_FILE
    if not state.exists():
        raise UserError(f"{state}: missing; run `irldrive irl` first")
    return RunData(out=out, config=config, history=IRLHistory.load(state))


def held_out_scenarios(config: ExperimentConfig) -> tuple[jax.Array, SimState]:
    """The rollout key and the initial roads of the evaluation."""
    k_init, k_run = jax.random.split(jax.random.key(config.eval.seed))
    return k_run, random_scenarios(k_init, config.eval.episodes, config.sim)


def figure_scenarios(config: ExperimentConfig) -> tuple[jax.Array, SimState]:
    """The rollout key and the initial roads of Figure 3's four fixed scenarios (SCENARIO_NAMES)."""
    return jax.random.key(config.eval.seed + 1), stack_states(
        [fixed_scenario(n, config.sim) for n in SCENARIO_NAMES]
    )


def driving_metrics(
    batch: EpisodeBatch, config: ExperimentConfig, *, views: StruckCarViews | None = None
) -> dict[str, Any]:
    """Collision rate, lane keeping and lateral jerk of a batch of episodes (NumPy floats); `views`:
    the batch's `struck_car_views`, if already computed."""
    b = jax.device_get(batch)
    crash = collision_rate(np.asarray(b.collision))
    lk = lane_keeping(
        b.lane,
        b.lateral_offset,
        b.valid,
        tolerance=config.eval.lane_tolerance,
        lane_change_window=config.eval.lane_change_window,
    )
    jerk = lateral_jerk(b.ego[..., 2], b.valid, speed=config.sim.speed, dt=config.sim.dt)
    kinds = batch_collision_kinds(b, config.sim)
    sight = sight_of(struck_car_views(b, config.sim) if views is None else views, config.sim.dt)
    time_in_lane = np.bincount(b.lane[b.valid], minlength=config.sim.n_lanes) / max(1, int(b.valid.sum()))
    return {
        "collision_rate": crash.value,
        "collision_rate_ci95": [crash.low, crash.high],
        "collisions_by_kind": kinds._asdict(),
        # counts only (a mixture sums them over its components' runs, as collisions_by_kind)
        "collision_sight": {"car_collisions": sight.collisions, "lost_from_view": int(sight.lost.sum())},
        # medians (m/s; None without such a collision), which do not mix: None for a mixture
        "struck_car_speed": sight.median_struck_speeds(),
        "lane_keeping": lk.share_within,
        "mean_abs_lane_offset": lk.mean_abs_offset,
        "lane_changes_per_episode": lk.lane_changes_per_episode,
        "time_per_lane": [float(v) for v in time_in_lane],
        "rms_lateral_jerk": jerk.rms,
        "max_lateral_jerk": jerk.maximum,
        "mean_episode_length": float(np.mean(b.length)),
    }


UNMIXED = ("struck_car_speed",)
"""Metrics of one policy's episodes that a mixture's components do not combine into (medians)."""


def _mix(records: list[dict[str, Any]], weights: list[float]) -> dict[str, Any]:
    """lambda-weighted mean of metric records (maxima take the maximum; UNMIXED: None)."""
    if len(records) == 1:
        return records[0]
    out: dict[str, Any] = {}
    for key in records[0]:
        values = [r[key] for r in records]
        if key in UNMIXED:
            out[key] = None
        elif isinstance(values[0], dict):  # counts: summed over the components' runs
            out[key] = {k: sum(v[k] for v in values) for k in values[0]}
        elif key.startswith("max_"):
            out[key] = max(values)
        else:
            out[key] = (np.tensordot(np.asarray(weights), np.asarray(values, np.float64), axes=1)).tolist()
    return out


def evaluate_run(out: Path, *, episodes: int | None = None) -> dict[str, Any]:
    """Evaluate a finished run; writes evaluation.json, table1.md and table1.csv into it.

    `episodes`: drive that many held-out scenarios instead of the run's `eval.episodes` (the first
    ones are the same roads: `random_scenarios` draws each from its index)."""
    run = load_run(out)
    config, history = run.config, run.history
    if episodes is not None:
        try:  # EvalConfig checks the count
            config = dataclasses.replace(config, eval=dataclasses.replace(config.eval, episodes=episodes))
        except ValueError as e:
            raise UserError(f"--episodes: {e}") from None
    key, initial = held_out_scenarios(config)
    gamma = config.dqn.gamma
    absorbing = config.dqn.absorbing_collisions

    expert_batch = rollout_episodes(
        scripted_policy(config.demos.expert, config.sim), key, initial, config.sim
    )
    expert = driving_metrics(expert_batch, config)
    reward = own_reward(config, history, run.out)

    def mu_and_values(batch: EpisodeBatch) -> tuple[np.ndarray, np.ndarray | None]:
        """mu (float64, `irldrive.data.feature_expectations`) of a batch of episodes, and each episode's
        (1 - gamma) discounted return by the agent's own reward, (E,) float64 (None for a mixture),
        from one computation of the episodes' discounted feature sums."""
        sums = batch_episode_feature_sums(batch, gamma, n_bins=config.sim.n_bins, absorbing=absorbing)
        mu = np.asarray(jax.numpy.mean(sums, axis=0), np.float64)  # as feature_expectations_from_batch
        values = None if reward is None else np.asarray(sums, np.float64) @ np.asarray(reward[1], np.float64)
        return mu, values

    def drive(agent: Agent, figure: Path | None) -> tuple[dict[str, Any], np.ndarray, np.ndarray | None]:
        """The metrics, mu and episode values of a policy (one network, or a mixture by linearity, which
        has no values: see the module docstring), on these roads."""
        records, mus = [], []
        values = None
        main_component = max(range(len(agent)), key=lambda c: agent[c][1])
        for c, (network, _) in enumerate(agent):
            batch = rollout_greedy(network, key, initial, config.sim)
            views = struck_car_views(batch, config.sim)  # once, for the metrics and the figure
            records.append(driving_metrics(batch, config, views=views))
            if figure is not None and c == main_component:
                write_collisions_figure(batch, config.sim, figure, views=views)
            mu, values = mu_and_values(batch)
            mus.append(mu)
        lam = [p for _, p in agent]
        return _mix(records, lam), np.tensordot(np.asarray(lam), np.stack(mus), axes=1), values

    mu_e, expert_values = mu_and_values(expert_batch)
    loop: dict[str, Any] | None = None
    driven: list[tuple[dict[str, Any], np.ndarray | None]] = []  # the others, with their episode values
    if config.final.retrain:  # the loop's own final policy, beside the retrained agent
        loop, mu_loop, loop_values = drive(loop_agent(config, history, run.out), None)
        driven.append((loop, loop_values))
        loop_gaps = gap_table(mu_e, mu_loop, n_bins=config.sim.n_bins)
        loop["max_table1_gap"] = float(table1_cells(loop_gaps).max())
        loop["max_feature_gap"] = float(loop_gaps.max())
    agent, mu_a, agent_values = drive(final_agent(config, history, run.out), run.out / COLLISIONS_FIGURE)
    driven.append((agent, agent_values))

    if expert_values is not None:  # who drives better by the agent's own objective
        expert["value_under_own_reward"] = float(expert_values.mean())
        for record, values in driven:
            assert values is not None  # a single policy's reward: every policy has values
            gap = values - expert_values  # paired: the same roads and traffic
            record["value_under_own_reward"] = float(values.mean())
            record["value_gap_to_expert_stderr"] = (
                float(gap.std(ddof=1) / np.sqrt(len(gap))) if len(gap) > 1 else None
            )

    gaps = gap_table(mu_e, mu_a, n_bins=config.sim.n_bins)
    cells = table1_cells(gaps)
    paper = paper_table1()
    agent["max_table1_gap"] = float(cells.max())
    expert["max_table1_gap"] = 0.0
    result = {
        "run": str(run.out),
        "episodes": config.eval.episodes,
        "seed": config.eval.seed,
        "final_policy": {
            "rule": config.irl.final_policy,
            "iterations": {str(k): v for k, v in final_choice(config, history).items()},
            "retrained": config.final.retrain,
            "retrain_env_steps": config.final.dqn.total_steps if config.final.retrain else 0,
        },
        "irl_iterations_done": history.done,
        "t_final": history.ts[-1],
        "agent": agent,
        "expert": expert,
        # Flat keys for scripts: each figure for agent and expert.
        **{
            f"{k}": {"agent": agent[k], "expert": expert[k]}
            for k in (
                "collision_rate",
                "lane_keeping",
                "mean_abs_lane_offset",
                "rms_lateral_jerk",
                "max_lateral_jerk",
                "max_table1_gap",
                "value_under_own_reward",
            )
            if k in agent
        },
        "own_reward_iteration": None if reward is None else reward[0],
        "loop_agent": loop,
        "max_feature_gap": float(gaps.max()),
        "max_feature_gap_at": [int(v) for v in np.unravel_index(int(np.argmax(gaps)), gaps.shape)],
        "paper_max_table1_gap": float(paper.max()),
        "table1_gaps": cells.tolist(),
        "feature_gaps": gaps.tolist(),
        "mu_expert": mu_e.tolist(),
        "mu_agent": mu_a.tolist(),
    }
    atomic_write_text(run.out / EVALUATION_FILE, json.dumps(result, indent=1) + "\n")
    atomic_write_text(run.out / "table1.md", table1_markdown(cells, paper) + "\n")
    atomic_write_text(run.out / "table1.csv", table1_csv(cells, paper))
    return result
