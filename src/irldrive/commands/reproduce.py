"""`irldrive reproduce`: the paper's experiment end to end (what `make reproduce` runs).

Generates the demonstrations, runs IRL, trains the final agent on the final weights (`final.retrain`),
evaluates it against the expert and writes the report, all into one run directory. Running it again
continues the same run (a finished run is only evaluated and reported again); a different
configuration needs another --out. `--quick` does the same on tiny settings in well under a minute
(the test suite runs it).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from irldrive.commands.common import add_config_arguments, prepare_run_dir
from irldrive.config import differing_fields, to_dict
from irldrive.data.trajectories import Trajectories
from irldrive.eval.evaluate import evaluate_run, load_run
from irldrive.eval.report import loop_figures, write_report
from irldrive.experiment import FINAL_DQN, IRL_DQN, ExperimentConfig
from irldrive.experts.generate import scripted_demonstrations
from irldrive.irl.demos import expert_feature_expectations
from irldrive.irl.final_agent import final_rl_dir, train_final_agent
from irldrive.irl.final_ahead import FinalAgentAhead
from irldrive.irl.loop import IRLHistory, run_irl
from irldrive.rl.monitor import METRICS_FILE, read_metrics
from irldrive.warm_up import make_room, start_warm_up, stop

DEMOS_FILE = "demos.npz"

_QUICK_DQN = {
    "n_envs": 8,
    "buffer_size": 4000,
    "learning_starts": 400,
    "batch_size": 32,
    "chunk_steps": 800,
}
# The final agent's quick DQN is the IRL step's (every field where it differs from the final agent's
# DQN, and the sizes above), so that both share one compiled training chunk; its budget is two RL steps'.
_QUICK_FINAL_DQN = {
    **{k: to_dict(IRL_DQN)[k] for k in differing_fields(FINAL_DQN, IRL_DQN)},
    **_QUICK_DQN,
    "total_steps": 1600,
}
QUICK_OVERRIDES: tuple[str, ...] = (
    "name=quick",
    "demos.episodes=8",
    *(f"dqn.{k}={v}" for k, v in _QUICK_DQN.items()),
    "irl.iterations=2",
    "irl.rl_iterations=200",
    "irl.mu_episodes=16",
    "eval.episodes=16",
    "eval.figure_iterations=[1, 2]",
    "eval.figure_steps=40",
    *(f"final.dqn.{k}={json.dumps(v)}" for k, v in _QUICK_FINAL_DQN.items()),
)
"""--quick: every stage, on settings small enough for the test suite."""


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "reproduce",
        help="the paper's experiment end to end: demonstrations, IRL, evaluation, report",
        description="Demonstrations -> IRL -> evaluate -> report into --out (default runs/paper, or "
        "runs/quick with --quick). Without --config the built-in defaults are the paper's configuration "
        "(configs/paper.toml spells them out). Re-running continues the same run.",
    )
    add_config_arguments(p)
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/paper, runs/quick)")
    p.add_argument("--quick", action="store_true", help="tiny settings: every stage in well under a minute")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def reproduce(
    out: Path, config_path: Path | None, overrides: list[str], *, progress: bool = True
) -> tuple[ExperimentConfig, Path]:
    """Run every stage into `out`; returns the config and the report's path."""
    resume = (out / "config.toml").exists()  # re-running continues the run (refusing another config)
    config = prepare_run_dir(out, config_path, overrides, resume=resume, command="reproduce")
    warm_up = start_warm_up(config)  # compiles the later stages' programs meanwhile, on another core
    try:
        ahead = FinalAgentAhead(config, out, on_start=lambda: make_room(warm_up))
        return config, _stages(config, out, ahead, resume=resume, progress=progress)
    finally:
        stop(warm_up)


def _stages(
    config: ExperimentConfig, out: Path, ahead: FinalAgentAhead, *, resume: bool, progress: bool
) -> Path:
    """Demonstrations, IRL, the final agent (`ahead` starts it beside the last RL step where it
    can), evaluation and report; returns the report's path."""
    clock = _StageClock()
    demos = out / DEMOS_FILE
    if not demos.exists():
        print(f"[1/4] {config.demos.episodes} demonstrations of the scripted expert -> {demos}")
        trajectories = scripted_demonstrations(
            config.demos.expert, config.sim, episodes=config.demos.episodes, seed=config.demos.seed
        )
        trajectories.save(demos)
        n_crash = int(trajectories.episode_collision.sum())
        print(f"      {trajectories.n_steps} steps, {n_crash} collisions")
    else:
        print(f"[1/4] demonstrations: {demos} ({Trajectories.load(demos).n_episodes} episodes)")
    clock.lap("demonstrations")
    print(
        f"[2/4] IRL: {config.irl.method}, {config.irl.iterations} iterations of {config.irl.rl_iterations} DQN iterations"
    )
    mu_e = expert_feature_expectations(demos, config)
    try:
        history = run_irl(config, mu_e, out, resume=resume, progress=progress)
        clock.lap("IRL")
        if ahead.started:
            return _evaluation_beside_final_agent(config, out, history, ahead, clock, progress=progress)
    finally:
        ahead.stop()
    if config.final.retrain:
        print(
            f"[3/4] the final agent: a DQN trained on the final weights ({config.final.dqn.total_steps:,} env steps)"
        )
        train_final_agent(config, history, out, progress=progress)
        clock.lap("final agent")
    else:
        print("[3/4] the final agent: the loop's final policy (final.retrain = false)")
    print(f"[4/4] evaluation on {config.eval.episodes} held-out scenarios, figures and report")
    _print_evaluation(evaluate_run(out))
    clock.lap("evaluation")
    report = write_report(out)
    clock.lap("report")
    print(f"time: {clock.summary()}")
    return report


def _evaluation_beside_final_agent(
    config: ExperimentConfig,
    out: Path,
    history: IRLHistory,
    ahead: FinalAgentAhead,
    clock: _StageClock,
    *,
    progress: bool,
) -> Path:
    """Stages 3 and 4 while the final agent trains in its second process (`irldrive.irl.final_ahead`):
    the expert's and the loop policy's evaluation and the loop's figures first, then the agent's."""
    print(
        f"[3/4] the final agent: a DQN trained on the final weights ({config.final.dqn.total_steps:,} env "
        f"steps), in a second process since RL step {config.irl.iterations} began"
    )
    print(
        f"[4/4] evaluation on {config.eval.episodes} held-out scenarios (the expert and the loop's policy "
        "while the final agent trains), figures and report"
    )
    drawn: dict[str, Path] = {}

    def before_agent() -> None:
        drawn.update(loop_figures(load_run(out)))
        clock.lap("expert and loop evaluation")
        ahead.finish(history, progress=progress)
        clock.lap("waiting for the final agent")

    _print_evaluation(evaluate_run(out, before_agent=before_agent))
    clock.lap("agent evaluation")
    report = write_report(out, drawn=drawn)
    clock.lap("report")
    records = read_metrics(final_rl_dir(out) / METRICS_FILE)
    trained = f"; the final agent trained {records[-1]['wall_seconds']:.0f} s beside them" if records else ""
    print(f"time: {clock.summary()}{trained}")
    return report


def _print_evaluation(ev: dict[str, Any]) -> None:
    a, e = ev["agent"], ev["expert"]
    print(
        f"      collisions: agent {a['collision_rate']:.1%}, expert {e['collision_rate']:.1%}; "
        f"max Table 1 gap {a['max_table1_gap']:.3f} (paper {ev['paper_max_table1_gap']:.3f})"
    )
    if ev["loop_agent"] is not None:
        lp = ev["loop_agent"]
        print(
            f"      the loop's own final policy: collisions {lp['collision_rate']:.1%}, "
            f"max Table 1 gap {lp['max_table1_gap']:.3f}"
        )


class _StageClock:
    """Wall time per stage of this call (a resumed stage counts only what it did now)."""

    def __init__(self) -> None:
        self.start = self.last = time.perf_counter()
        self.laps: list[tuple[str, float]] = []

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.laps.append((stage, now - self.last))
        self.last = now

    def summary(self) -> str:
        """The total and each stage: "2m35s (demonstrations 18 s, IRL 61 s, ...)"."""
        minutes, seconds = divmod(round(self.last - self.start), 60)
        stages = ", ".join(f"{name} {s:.0f} s" for name, s in self.laps)
        return f"{minutes}m{seconds:02d}s ({stages})"


def run(args: argparse.Namespace) -> int:
    overrides = [*QUICK_OVERRIDES, *args.set] if args.quick else list(args.set)
    out = args.out if args.out is not None else Path("runs/quick" if args.quick else "runs/paper")
    _, report = reproduce(out, args.config, overrides, progress=not args.no_progress)
    print(f"report: {report}")
    return 0
