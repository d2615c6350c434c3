"""The stages of an experiment, in order, each a whole run in its own folder of the run directory
(`irldrive.run_dirs`) that reads its input from the folders before it:

    demonstrations   config.demos          -> demos/demos.npz
    irl_loop         demos/demos.npz       -> irl/ (the loop's weights, policies and feature expectations)
    final_agent      irl/iterations/NN/weights.npy -> final/ (an `irldrive train` run) and q_network.npz
    evaluate_run     irl/, final/          -> evaluation.json, table1.md, table1.csv
    write_report     all of the above      -> report.md, figures/

A stage whose output exists is read back (or continued from its checkpoints), so calling the
sequence again continues a killed run. `irldrive reproduce` runs all five (`run_experiment`),
`irldrive irl` the loop and the final agent on a demonstrations file.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from irldrive.data.trajectories import Trajectories
from irldrive.experiment import ExperimentConfig
from irldrive.irl.loop import IRLHistory
from irldrive.run_dirs import demos_file, irl_dir

Log = Callable[[str], None]


def demonstrations(config: ExperimentConfig, run: Path | str, *, log: Log = print) -> Path:
    """The scripted expert's `demos.episodes` demonstrations in `<run>/demos/` (made once)."""
    from irldrive.experts.generate import scripted_demonstrations

    path = demos_file(run)
    if path.exists():
        log(f"demonstrations: {path} ({Trajectories.load(path).n_episodes} episodes)")
        return path
    log(f"{config.demos.episodes} demonstrations of the scripted expert -> {path}")
    demos = config.demos
    trajectories = scripted_demonstrations(demos.expert, config.sim, episodes=demos.episodes, seed=demos.seed)
    trajectories.save(path)
    log(f"{trajectories.n_steps} steps, {int(trajectories.episode_collision.sum())} collisions")
    return path


def irl_loop(
    config: ExperimentConfig,
    demos: Path | str,
    run: Path | str,
    *,
    resume: bool,
    progress: bool = True,
    log: Log = print,
) -> IRLHistory:
    """The IRL loop on the demonstrations in `demos`, in `<run>/irl/`; `resume` continues it."""
    from irldrive.irl.demos import expert_feature_expectations
    from irldrive.irl.loop import run_irl

    mu_e = expert_feature_expectations(Path(demos), config)
    log(
        f"IRL: {config.irl.method}, {config.irl.iterations} iterations of {config.irl.rl_iterations} "
        "DQN iterations"
    )
    return run_irl(config, mu_e, irl_dir(run), resume=resume, progress=progress, log=log)


def final_agent(
    config: ExperimentConfig, history: IRLHistory, run: Path | str, *, progress: bool = True, log: Log = print
) -> None:
    """The final agent in `<run>/final/` (`irldrive.irl.final_agent`), where `final.retrain` asks
    for one; else the loop's final policy is the agent."""
    from irldrive.irl.final_agent import train_final_agent

    if not config.final.retrain:
        log("the final agent: the loop's final policy (final.retrain = false)")
        return
    train_final_agent(config, history, run, progress=progress, log=log)


def run_experiment(
    config: ExperimentConfig, run: Path | str, *, resume: bool, progress: bool = True, log: Log = print
) -> tuple[dict[str, Any], Path]:
    """Every stage into `run`, whose config.toml holds `config`; returns the evaluation (as in
    evaluation.json) and the report's path. The last line logged is the wall time of each stage."""
    from irldrive.eval.evaluate import evaluate_run
    from irldrive.eval.report import write_report

    clock = StageClock()
    log("[1/5] demonstrations")
    demos = demonstrations(config, run, log=log)
    clock.lap("demonstrations")
    log("[2/5] the IRL loop")
    history = irl_loop(config, demos, run, resume=resume, progress=progress, log=log)
    clock.lap("IRL")
    log("[3/5] the final agent")
    final_agent(config, history, run, progress=progress, log=log)
    clock.lap("final agent")
    log(f"[4/5] evaluation on {config.eval.episodes} held-out scenarios")
    evaluation = evaluate_run(Path(run))
    log(evaluation_summary(evaluation))
    clock.lap("evaluation")
    log("[5/5] figures and report")
    report = write_report(Path(run))
    clock.lap("report")
    log(f"time: {clock.summary()}")
    return evaluation, report


def evaluation_summary(ev: dict[str, Any]) -> str:
    """The evaluation's headline figures in one or two lines."""
    a, e = ev["agent"], ev["expert"]
    text = (
        f"collisions: agent {a['collision_rate']:.1%}, expert {e['collision_rate']:.1%}; "
        f"max Table 1 gap {a['max_table1_gap']:.3f} (paper {ev['paper_max_table1_gap']:.3f})"
    )
    if ev["loop_agent"] is not None:
        lp = ev["loop_agent"]
        text += (
            f"\nthe loop's own final policy: collisions {lp['collision_rate']:.1%}, "
            f"max Table 1 gap {lp['max_table1_gap']:.3f}"
        )
    return text


class StageClock:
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
