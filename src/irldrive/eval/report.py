"""`report`: the figures of a finished, evaluated run and report.md, stating where it differs from the paper."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jax
import numpy as np
import tomli_w

from irldrive.config import differing_fields
from irldrive.errors import UserError
from irldrive.eval.collisions import LOST_SECONDS
from irldrive.eval.evaluate import RunData, figure_scenarios, load_run
from irldrive.eval.figures import margin_figure, scenario_paths_figure, weights_figure
from irldrive.eval.rollouts import rollout_agent, rollout_greedy
from irldrive.eval.table1 import paper_table1, table1_markdown
from irldrive.experiment import ExperimentConfig, experiment_to_dict
from irldrive.experts.scripted import scripted_policy
from irldrive.io import atomic_write_text
from irldrive.irl.loop import final_choice, load_iteration_network
from irldrive.platform_record import platform_summary, read_platforms
from irldrive.render.drawing import new_figure, save_figure
from irldrive.rl.config import DQNConfig
from irldrive.rl.monitor import plot_learning_curve, read_metrics
from irldrive.runfiles import (
    COLLISIONS_FIGURE,
    EVALUATION_FILE,
    METRICS_FILE,
    REPORT_FILE,
    WEIGHTS_FILE,
    final_dir,
    irl_dir,
    iteration_dir,
)
from irldrive.sim.rollout import EpisodeBatch
from irldrive.sim.scenarios import SCENARIO_DESCRIPTIONS, SCENARIO_NAMES

PAPER_COLLISION_RATE = 0.0


def _episode_arrays(batch: EpisodeBatch, steps: int) -> dict[str, dict[str, np.ndarray]]:
    """Per scenario (batch row), the first `steps` steps of its episode as plotting arrays."""
    b = jax.device_get(batch)
    out = {}
    for r, name in enumerate(SCENARIO_NAMES):
        n = min(int(b.length[r]) + 1, steps + 1)
        out[name] = {
            "xy": np.asarray(b.ego[r, :n, :2]),
            "car_xy": np.asarray(b.cars[r, :n, :, :2]),
            "car_active": np.asarray(b.car_active[r, :n]),
            "collision": np.asarray(bool(b.collision[r]) and int(b.length[r]) + 1 <= steps + 1),
        }
    return out


def loop_figures(run: RunData) -> dict[str, Path]:
    """The figures of the IRL loop (weights, t, Figure 3's paths, the RL steps' curves): name -> path."""
    config, history, out = run.config, run.history, run.out
    figs = out / "figures"
    best = _final_iteration(run)
    paths: dict[str, Path] = {}
    weights_file = iteration_dir(irl_dir(out), best) / WEIGHTS_FILE
    if not weights_file.exists():
        raise UserError(
            f"{weights_file}: missing; the report draws the paper's weights per sensor and bin, which "
            f"a reward network ({config.irl.method}) has not: evaluate it with `irldrive evaluate`"
        )
    w_final = np.load(weights_file)
    paths["weights"] = weights_figure(w_final, config.sim, figs / "weights.png")
    paths["margin"] = margin_figure(history.ts, figs / "margin.png", epsilon=config.irl.epsilon or None)

    key, initial = figure_scenarios(config)
    steps = config.eval.figure_steps
    expert = _episode_arrays(
        rollout_agent(scripted_policy(config.demos.expert, config.sim), key, initial, config.sim), steps
    )
    shown = [i for i in config.eval.figure_iterations if i <= history.done] or [history.done]
    agents = {
        i: _episode_arrays(
            rollout_greedy(load_iteration_network(irl_dir(out), i), key, initial, config.sim), steps
        )
        for i in shown
    }
    paths["scenarios"] = scenario_paths_figure(
        config.sim, SCENARIO_NAMES, expert, agents, figs / "scenarios.png", descriptions=SCENARIO_DESCRIPTIONS
    )
    paths["learning_curves"] = learning_curves_figure(
        irl_dir(out), history.done, figs / "learning_curves.png"
    )
    return paths


def final_agent_figures(run: RunData) -> dict[str, Path]:
    """The final agent's training curve (`final.retrain`), if it was trained: name -> path."""
    final_log = final_dir(run.out) / METRICS_FILE
    if not (run.config.final.retrain and final_log.exists()):
        return {}
    path = run.out / "figures" / "final_learning_curve.png"
    plot_learning_curve(
        read_metrics(final_log), path, title=f"the final agent: a DQN on r = w({_final_iteration(run)})·phi"
    )
    return {"final_learning_curve": path}


def _final_iteration(run: RunData) -> int:
    """The iteration of the loop's final policy (of its main component for a mixture)."""
    choice = final_choice(run.config, run.history)
    return max(choice, key=lambda k: choice[k])


def learning_curves_figure(out: Path, iterations: int, path: Path) -> Path:
    """Each RL step's training curve: mean episode return and collision rate over env steps."""
    fig, axes = new_figure(ncols=2, figsize=(11.0, 3.8))
    for i in range(1, iterations + 1):
        log = iteration_dir(out, i) / "rl" / METRICS_FILE
        if not log.exists():
            continue
        recs = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
        x = [r["env_steps"] for r in recs]
        for ax, key in zip(axes, ("episode_return", "collision_rate"), strict=True):
            y = [np.nan if r[key] is None else r[key] for r in recs]
            ax.plot(x, y, marker=".", label=f"iteration {i}")
    for ax, label in zip(
        axes, ("mean episode return (w·phi)", "collision rate of ended episodes"), strict=True
    ):
        ax.set_xlabel("env steps in the RL step")
        ax.set_ylabel(label)
        ax.legend(fontsize="x-small", ncol=2)
    return save_figure(fig, path)


def weight_pattern(w: np.ndarray, n_sensors: int, n_bins: int) -> dict[str, Any]:
    """The two patterns the paper reads off its Figure 2, checked on a weight vector."""
    weights = np.asarray(w, np.float64).reshape(n_sensors, n_bins)
    w0 = weights[0]
    seen = np.nonzero(w0)[0]
    rank = np.corrcoef(np.argsort(np.argsort(w0[seen])), seen)[0, 1] if len(seen) > 2 else float("nan")
    return {
        "sensor0_rank_correlation_with_distance": float(rank),
        "sensor0_grows_with_distance": bool(rank > 0.5),
        "sensor0_peak_bin": int(np.argmax(w0)),
        "sensor6_peak_bin": int(np.argmax(weights[6])),
        "sensor6_peaks_at_the_wall": bool(int(np.argmax(weights[6])) == 0),
    }


def _fmt(v: Any, pct: bool = False) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "n/a"
    return f"{100 * v:.1f}%" if pct else f"{v:.3f}"


TRAIN_DEFAULTS = DQNConfig()
"""`irldrive train`'s DQN, against which the report names the final agent's settings."""


def _final_agent_text(run: RunData, best: int, rel: dict[str, str]) -> tuple[str, str]:
    """The report's sentence on what the evaluated agent is, and its learning curve's image line."""
    if not run.config.final.retrain:
        return "The agent evaluated below is the loop's final policy (`final.retrain = false`).\n", ""
    log = final_dir(run.out) / METRICS_FILE
    records = read_metrics(log) if log.exists() else []
    trained_in = f" (trained in {records[-1]['wall_seconds']:.0f} s)" if records else ""
    dqn = run.config.final.dqn
    changed = [
        f"{name} = {getattr(dqn, name)}"
        for name in differing_fields(TRAIN_DEFAULTS, dqn)
        if name != "total_steps"
    ]
    how = f"`irldrive train`'s DQN with {', '.join(changed)}" if changed else "`irldrive train`'s defaults"
    line = (
        f"The agent evaluated below: a fresh DQN trained on r = w({best})·phi for "
        f"{dqn.total_steps:,} env steps with {how}{trained_in} "
        '(`[final]`; the paper: "we trained the DQN using the rewards computed by the final weights"); '
        "the loop's own final policy is shown beside it.\n"
    )
    curve = rel.get("final_learning_curve")
    return line, (f"\n![the final agent's learning curve]({curve})\n" if curve else "")


def _struck_speeds(speeds: dict[str, float | None] | None, config: ExperimentConfig) -> str:
    """A sentence on the struck cars' median speeds against the simulator's range ("" for a mixture
    or an evaluation written before they were measured)."""
    if not speeds:
        return ""
    parts = [f"{where} drove at a median {v:.1f} m/s" for where, v in speeds.items() if v is not None]
    if not parts:
        return ""
    sim = config.sim
    return (
        f" The cars struck {', those struck '.join(parts)} (the other cars drive at "
        f"{sim.car_speed_min:g}-{sim.car_speed_max:g} m/s, the agent at {sim.speed:g}; one frame of binned "
        "readings does not show the closing speed)."
    )


def _value_verdict(gap: float, stderr: float | None) -> str:
    """What the agent's value minus the expert's, by the agent's own reward, says (two standard errors
    apart, or not)."""
    if stderr is not None and abs(gap) <= 2 * stderr:
        return (
            "within two standard errors of each other, so these scenarios do not tell whether the DQN "
            "fell short of its reward's best policy or the reward pays for the agent's way of driving."
        )
    if gap < 0:
        return (
            "the expert drives better by the agent's own objective, so the DQN did not find that "
            "reward's best policy (the RL step falls short, not only the reward)."
        )
    return (
        "the learned reward pays the agent's way of driving, crashes and all, more than the expert's "
        "(the reward falls short, not only the RL step)."
    )


def driving_table(
    agent: dict[str, Any], loop: dict[str, Any] | None, expert: dict[str, Any], *, lane_tolerance: float
) -> str:
    """The report's Markdown table of driving metrics: the agent, the loop's own final policy (when
    the agent was retrained), the expert and the paper's words."""
    columns = [agent, expert] if loop is None else [agent, loop, expert]

    def row(label: str, cell: Any, paper: str = "n/a") -> str:
        return f"| {label} | {' | '.join(cell(r) for r in columns)} | {paper} |"

    def metric(key: str, pct: bool = False) -> Any:
        return lambda r: _fmt(r[key], pct)

    def collisions(r: dict[str, Any]) -> str:
        low, high = r["collision_rate_ci95"]
        ci = f" (95% CI {_fmt(low, True)}-{_fmt(high, True)})" if r is agent else ""
        return _fmt(r["collision_rate"], True) + ci

    header = (
        "| metric | agent |"
        + (" the loop's policy |" if loop is not None else "")
        + " expert | paper (agent) |"
    )
    return "\n".join(
        [
            header,
            "|---|" + "---|" * (len(columns) + 1),
            row("collision rate", collisions, "0%"),
            row(
                "collisions by kind (wall / car ahead / beside / unseen behind the centre)",
                lambda r: " / ".join(str(v) for v in r.get("collisions_by_kind", {}).values()),
            ),
            row(
                f"lane keeping: share within {lane_tolerance} m of a lane centre, outside lane changes",
                metric("lane_keeping", True),
                '"maintaining its position in the lane"',
            ),
            row("mean abs lateral offset outside lane changes (m)", metric("mean_abs_lane_offset")),
            row("lane changes per episode", metric("lane_changes_per_episode")),
            row("time per lane (0 = right)", lambda r: ", ".join(_fmt(v, True) for v in r["time_per_lane"])),
            row("RMS lateral jerk (m/s^3)", metric("rms_lateral_jerk"), '"close to the expert\'s"'),
            row("max lateral jerk (m/s^3)", metric("max_lateral_jerk")),
            row("mean episode length (steps)", metric("mean_episode_length")),
            row(
                "largest Table 1 gap (sensors 0-6, bins 0-7)",
                lambda r: "-" if r is expert else _fmt(r["max_table1_gap"]),
                f"{paper_table1().max():.3f}",
            ),
        ]
        + (
            [
                row(
                    "value by the agent's own reward, w·mu (the difference from the expert's: its standard error)",
                    lambda r: (
                        _fmt(r["value_under_own_reward"])
                        + (
                            f" ({_fmt(r['value_gap_to_expert_stderr'])})"
                            if r.get("value_gap_to_expert_stderr") is not None
                            else ""
                        )
                    ),
                )
            ]
            if "value_under_own_reward" in agent
            else []
        )
    )


def write_report(out: Path, *, loop_figure_paths: dict[str, Path] | None = None) -> Path:
    """Figures and report.md for an evaluated run; returns the report's path. loop_figure_paths:
    `loop_figures`' result, drawn before (else drawn here)."""
    run = load_run(out)
    eval_path = run.out / EVALUATION_FILE
    if not eval_path.exists():
        raise UserError(f"{eval_path}: missing; run `irldrive evaluate {run.out}` first")
    ev = json.loads(eval_path.read_text())
    figs = {
        **(loop_figures(run) if loop_figure_paths is None else loop_figure_paths),
        **final_agent_figures(run),
    }
    config, history = run.config, run.history
    choice = final_choice(config, history)
    best = _final_iteration(run)
    w_final = np.load(iteration_dir(irl_dir(run.out), best) / WEIGHTS_FILE)
    pattern = weight_pattern(w_final, config.sim.n_sensors, config.sim.n_bins)
    a, e = ev["agent"], ev["expert"]
    cells = np.asarray(ev["table1_gaps"])
    paper = paper_table1()
    differ: list[str] = []
    if a["collision_rate"] > PAPER_COLLISION_RATE:
        differ.append(
            f"The agent collided in {_fmt(a['collision_rate'], True)} of the held-out scenarios; the paper reports 0%."
        )
    if a["collision_rate"] > PAPER_COLLISION_RATE and "value_under_own_reward" in a:
        va, ve = a["value_under_own_reward"], e["value_under_own_reward"]
        se = a.get("value_gap_to_expert_stderr")
        i = ev["own_reward_iteration"]
        differ.append(
            f"By its own reward w({i})·phi the agent's value w·mu on these scenarios is {va:.3f} against the "
            f"collision-free expert's {ve:.3f}"
            + (f" (the difference's standard error {se:.3f}, episode by episode)" if se is not None else "")
            + ": "
            + _value_verdict(va - ve, se)
        )
    kinds = a.get("collisions_by_kind", {})
    n_crash = sum(kinds.values())
    if n_crash and kinds.get("car_unseen", 0) >= 0.5 * n_crash:
        differ.append(
            f"{kinds['car_unseen']} of the agent's {n_crash} collisions are with a car whose front was behind "
            "the agent's centre, outside all 13 sensor rays (they span -90 to +90 degrees from the centre): "
            "the agent cuts back in front of a car it has just passed, which the binned features cannot "
            "show (no rear sensors, no memory of the last frames). The expert reads the true state."
        )
    has_collisions_figure = (run.out / COLLISIONS_FIGURE).exists()
    sight = a.get("collision_sight", {})
    n_car, n_lost = sight.get("car_collisions", 0), sight.get("lost_from_view", 0)
    if n_car:
        differ.append(
            f"Of the agent's {n_car} collisions with a car, {n_lost} came after the car struck had been out of "
            f"every sensor's view for {LOST_SECONDS:g} s or more since it was first seen "
            "(`irldrive.eval.collisions`; the 13 rays are 15 degrees apart, so a car in the next lane "
            "20-38 m ahead reads on no sensor); in the "
            f"other {n_car - n_lost} the agent had the car in view, but for flickers between rays, and did not "
            "get out of its way."
            + _struck_speeds(a.get("struck_car_speed"), config)
            + (f" `{COLLISIONS_FIGURE}` draws the first four." if has_collisions_figure else "")
        )
    if cells.max() > paper.max():
        b, k = np.unravel_index(int(np.argmax(cells)), cells.shape)
        differ.append(
            f"The largest Table 1 gap is {cells.max():.3f} (sensor {k}, bin {b}), above the paper's largest, "
            f"{paper.max():.3f}."
        )
    if not pattern["sensor0_grows_with_distance"]:
        n_bins = config.sim.n_bins
        mu0 = np.asarray(history.mu_expert, np.float64).reshape(config.sim.n_sensors, n_bins)[0]
        far_share = float(mu0[-1] / max(mu0.sum(), 1e-12))
        peak = pattern["sensor0_peak_bin"]
        differ.append(
            "Sensor 0's weight does not grow with distance across its bins as in the paper's Figure 2 "
            f"(rank correlation {pattern['sensor0_rank_correlation_with_distance']:.2f}); its largest weight is in "
            f"bin {peak}"
            + (" (nothing within range ahead), as the paper's maximum" if peak == n_bins - 1 else "")
            + f". Why: the expert's sensor 0 reads its last bin in {far_share:.0%} of its discounted time, so "
            f"the other {n_bins - 1} bins hold little of mu_E or of the agents' mu, and w = mu_E - mu_bar there "
            "is a small difference of small numbers whose order across bins is noise."
        )
    if not pattern["sensor6_peaks_at_the_wall"]:
        differ.append(
            f"Sensor 6's weight peaks in bin {pattern['sensor6_peak_bin']}, not in bin 0 (next to the wall) as in the paper."
        )
    if history.done < config.irl.iterations and history.ts[-1] <= config.irl.epsilon:
        differ.append(
            f"The loop converged after {history.done} iterations (t <= epsilon), before the paper's 6."
        )
    total_seconds = float(np.sum(history.seconds))
    rows = "\n".join(
        f"| {i} | {history.ts[i]:.4f} | {np.linalg.norm(history.mu_expert - history.mus[i]):.4f} | "
        f"{_fmt(history.collision_rates[i], True)} | {history.seconds[i]:.1f} |"
        for i in range(len(history.ts))
    )
    rel = {k: p.relative_to(run.out).as_posix() for k, p in figs.items()}
    final_line, final_curve = _final_agent_text(run, best, rel)
    computed_on = platform_summary(read_platforms(run.out))
    platform_line = (
        ""
        if computed_on is None
        else f"{computed_on} The same config gives the same numbers, bit for bit, on the same processor "
        "model, JAX and XLA cores; another processor model gives others (`irldrive.platform_record`).\n"
    )
    driving = driving_table(a, ev.get("loop_agent"), e, lane_tolerance=config.eval.lane_tolerance)
    collisions = (
        "\n## The last 10 s before the first collisions with a car\n\n"
        "Thick blue: the car struck while some sensor saw it; dotted grey: while none did.\n\n"
        f"![collisions]({COLLISIONS_FIGURE})\n"
        if has_collisions_figure
        else ""
    )
    text = f"""# irldrive report: {config.name}

Projection-based IRL with a DQN (Sharifzadeh et al. 2016, Algorithm 1), method `{config.irl.method}`,
{history.done} IRL iterations of {config.irl.rl_iterations} DQN iterations ({config.rl_steps} env steps) each,
{config.demos.episodes} scripted demonstrations. The loop's final policy: `{config.irl.final_policy}` ->
{", ".join(f"iteration {k} ({v:.2f})" for k, v in choice.items())}. IRL wall time {total_seconds:.0f} s.
{final_line}
{platform_line}
## Where this run differs from the paper

{chr(10).join(f"- {d}" for d in differ) if differ else "- Nowhere measured: 0% collisions, every Table 1 gap at most the paper's largest, and the weight patterns of its Figure 2."}

## Driving on {ev["episodes"]} held-out scenarios (seed {ev["seed"]})

{driving}

Jerk is that of the lateral acceleration speed x yaw rate; with three steering angles every change of
action is a jump, so expert and agent are compared on equal terms, not with a smooth driver.

## Table 1: |mu_E - mu_A|, ours (paper's)

Feature expectations are (1 - gamma) sum_t gamma^t phi(s_t), gamma = {config.dqn.gamma}, over the same
held-out scenarios for expert and agent. Largest cell: ours {cells.max():.3f}, the paper's {paper.max():.3f}.
The full {config.sim.n_sensors} x {config.sim.n_bins} table is in evaluation.json (`feature_gaps`) and table1.csv holds these cells.

{table1_markdown(cells, paper)}

## The learned weights (the paper's Figure 2)

![weights]({rel["weights"]})

Sensor 0's weight against distance: rank correlation {pattern["sensor0_rank_correlation_with_distance"]:.2f}
(peak in bin {pattern["sensor0_peak_bin"]}); sensor 6 (the right side) peaks in bin {pattern["sensor6_peak_bin"]}
(bin 0 = within 2.4 m: beside the right wall).

## Paths in four fixed scenarios (the paper's Figure 3)

![scenarios]({rel["scenarios"]})

## The IRL loop

| iteration | t | ‖mu_E - mu(i)‖ | collisions in mu rollouts | seconds |
|---|---|---|---|---|
{rows}

![margin]({rel["margin"]})

![learning curves]({rel["learning_curves"]})
{final_curve}{collisions}
## Configuration

```toml
{tomli_w.dumps(experiment_to_dict(config))}```
"""
    path = run.out / REPORT_FILE
    atomic_write_text(path, text)
    return path
