"""`evaluate_run`: an IRL run's final agent, the loop's own final policy and the expert on the same
held-out seeded roads (`irldrive.eval.evaluation.evaluate`), side by side, into evaluation.json.

With `final.retrain` the agent is the DQN trained on the final weights (`irldrive.irl.final_agent`)
and the loop's own final policy is evaluated beside it (`loop_agent`); a mixed final policy is
evaluated exactly (`evaluate`'s mixtures).

`value_under_own_reward` asks who drives better by the agent's own objective: w(i)·mu on these roads
for agent, loop policy and expert, where w(i) (unit norm) is the reward the agent and the loop's
final policy were trained on and mu is (1 - gamma)-normalised; `value_gap_to_expert_stderr` is the
standard error of a policy's mean difference from the expert's, road by road. An expert clearly
ahead by the agent's own reward says the RL step did not find that reward's best policy; an agent
clearly ahead says the reward pays for the agent's way of driving, crashes and all. Absent for a
mixture (its components had different rewards).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import jax
import numpy as np

from irldrive.errors import UserError
from irldrive.eval.evaluation import Evaluation, evaluate
from irldrive.eval.figures import write_collisions_figure
from irldrive.eval.table1 import gap_table, paper_table1, table1_cells, table1_csv, table1_markdown
from irldrive.experiment import ExperimentConfig, load_experiment
from irldrive.experts.scripted import scripted_policy
from irldrive.io import atomic_write_text
from irldrive.irl.final_agent import final_agent, loop_agent, own_reward
from irldrive.irl.loop import IRLHistory, final_choice
from irldrive.runfiles import (
    COLLISIONS_FIGURE,
    CONFIG_FILE,
    EVALUATION_FILE,
    STATE_FILE,
    TABLE1_CSV_FILE,
    TABLE1_MD_FILE,
    irl_dir,
)
from irldrive.sim.scenarios import SCENARIO_NAMES, fixed_scenario, stack_states
from irldrive.sim.state import SimState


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


def figure_scenarios(config: ExperimentConfig) -> tuple[jax.Array, SimState]:
    """The rollout key and the initial roads of Figure 3's four fixed scenarios (SCENARIO_NAMES)."""
    return jax.random.key(config.eval.seed + 1), stack_states(
        [fixed_scenario(n, config.sim) for n in SCENARIO_NAMES]
    )


def held_out(config: ExperimentConfig, agent: Any) -> Evaluation:
    """An agent (a network, a policy or a mixture) on the run's held-out roads (`[eval]`)."""
    return evaluate(
        agent,
        config.sim,
        episodes=config.eval.episodes,
        seed=config.eval.seed,
        gamma=config.dqn.gamma,
        lane_tolerance=config.eval.lane_tolerance,
        lane_change_window=config.eval.lane_change_window,
    )


@dataclasses.dataclass(frozen=True)
class LoopEvaluation:
    """What `evaluate_run` measures without the final agent: the expert and the loop's own final
    policy on the held-out roads (`evaluate_loop`), so that it can run while the final agent trains."""

    episodes: int
    """The held-out roads driven (`eval.episodes`, or `evaluate_run`'s episodes)."""
    expert: Evaluation
    """The scripted expert's."""
    loop: Evaluation | None
    """The loop's final policy's, when a retrained final agent is the agent (else it is the agent)."""


def _run_config(run: RunData, episodes: int | None) -> ExperimentConfig:
    """The run's config, driving `episodes` held-out roads instead of `eval.episodes` where given."""
    if episodes is None:
        return run.config
    try:  # EvalConfig checks the count
        return dataclasses.replace(run.config, eval=dataclasses.replace(run.config.eval, episodes=episodes))
    except ValueError as e:
        raise UserError(f"--episodes: {e}") from None


def evaluate_loop(out: Path | str, *, episodes: int | None = None) -> LoopEvaluation:
    """The expert and (with `final.retrain`) the loop's own final policy of a run whose loop is done."""
    run = load_run(Path(out))
    config = _run_config(run, episodes)
    expert = held_out(config, scripted_policy(config.demos.expert, config.sim))
    loop = held_out(config, loop_agent(config, run.history, run.out)) if config.final.retrain else None
    return LoopEvaluation(episodes=config.eval.episodes, expert=expert, loop=loop)


def evaluate_run(
    out: Path | str, *, episodes: int | None = None, loop: LoopEvaluation | None = None
) -> dict[str, Any]:
    """Evaluate a finished run; writes evaluation.json, table1.md and table1.csv into it.

    episodes: drive that many held-out roads instead of the run's `eval.episodes` (the first ones
    are the same roads). loop: `evaluate_loop`'s result for the same roads, measured before (else
    measured here)."""
    run = load_run(Path(out))
    config, history = _run_config(run, episodes), run.history
    if loop is None:
        loop = evaluate_loop(out, episodes=episodes)
    if loop.episodes != config.eval.episodes:
        raise ValueError(
            f"the loop was evaluated on {loop.episodes} roads, the run asks for {config.eval.episodes}"
        )
    reward = own_reward(config, history, run.out)

    def metrics(ev: Evaluation) -> dict[str, Any]:
        record = dict(ev.metrics)
        if reward is not None:
            record["value_under_own_reward"] = float(ev.values(reward[1]).mean())
        return record

    expert_ev = loop.expert
    expert = metrics(expert_ev)
    mu_e = expert_ev.mu
    evaluations = []  # (record, evaluation) of the loop's policy and the agent
    loop_record: dict[str, Any] | None = None
    if loop.loop is not None:  # the loop's own final policy, beside the retrained agent
        loop_ev = loop.loop
        loop_record = metrics(loop_ev)
        loop_gaps = gap_table(mu_e, loop_ev.mu, n_bins=config.sim.n_bins)
        loop_record["max_table1_gap"] = float(table1_cells(loop_gaps).max())
        loop_record["max_feature_gap"] = float(loop_gaps.max())
        evaluations.append((loop_record, loop_ev))
    agent_ev = held_out(config, final_agent(config, history, run.out))
    agent = metrics(agent_ev)
    evaluations.append((agent, agent_ev))
    write_collisions_figure(
        agent_ev.first_batch, config.sim, run.out / COLLISIONS_FIGURE, views=agent_ev.first_views
    )
    mu_a = agent_ev.mu

    if reward is not None:  # paired on the same roads: the standard error of the mean difference
        expert_values = expert_ev.values(reward[1])
        for record, ev in evaluations:
            gap = ev.values(reward[1]) - expert_values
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
        "loop_agent": loop_record,
        "max_feature_gap": float(gaps.max()),
        "max_feature_gap_at": [int(v) for v in np.unravel_index(int(np.argmax(gaps)), gaps.shape)],
        "paper_max_table1_gap": float(paper.max()),
        "table1_gaps": cells.tolist(),
        "feature_gaps": gaps.tolist(),
        "mu_expert": mu_e.tolist(),
        "mu_agent": mu_a.tolist(),
    }
    atomic_write_text(run.out / EVALUATION_FILE, json.dumps(result, indent=1) + "\n")
    atomic_write_text(run.out / TABLE1_MD_FILE, table1_markdown(cells, paper) + "\n")
    atomic_write_text(run.out / TABLE1_CSV_FILE, table1_csv(cells, paper))
    return result
