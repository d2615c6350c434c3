"""The stages of an experiment, in order, each a whole run in its own folder of the run directory
(`irldrive.runfiles`) that reads its input from the folders before it:

    demonstrations   config.demos          -> demos/demos.npz
    irl_loop         demos/demos.npz       -> irl/ (the loop's weights, policies and feature expectations)
    evaluate_loop,   irl/                  -> the expert's and the loop policy's evaluations (in
      loop_figures                            memory) and the loop's figures/
    final_agent      irl/iterations/NN/weights.npy -> final/ (an `irldrive train` run) and q_network.npz
    evaluate_run     final/ and the above  -> evaluation.json, table1.md, table1.csv
    write_report     all of the above      -> report.md, the final agent's figures

The demonstrations, the loop and the final agent read back what exists (or continue it from its
checkpoints), so calling the sequence again continues a killed run; evaluations and figures are made
again by every call. `irldrive reproduce` runs them all (`run_experiment`), `irldrive irl` the loop
and the final agent on a demonstrations file. Both start the final agent in a second process beside
the loop's last RL step where its input allows (`FinalAgentBeside`); the loop's evaluation and
figures then run while it trains.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Generator
from pathlib import Path
from typing import Any

from irldrive.config import table_overrides, to_dict
from irldrive.data.trajectories import Trajectories
from irldrive.experiment import ExperimentConfig
from irldrive.irl.loop import IRLHistory
from irldrive.runfiles import CONFIG_FILE, demos_file, irl_dir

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
    from irldrive.irl.demos import expert_feature_expectations, expert_visits
    from irldrive.irl.loop import irl_method, run_irl

    mu_e = expert_feature_expectations(Path(demos), config)
    visits = expert_visits(Path(demos), config) if irl_method(config).uses_states else None
    log(
        f"IRL: {config.irl.method}, {config.irl.iterations} iterations of {config.irl.rl_iterations} "
        "DQN iterations"
    )
    return run_irl(
        config, mu_e, irl_dir(run), expert_visits=visits, resume=resume, progress=progress, log=log
    )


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
    config: ExperimentConfig,
    run: Path | str,
    *,
    resume: bool,
    progress: bool = True,
    log: Log = print,
    final_beside: bool = True,
) -> tuple[dict[str, Any], Path]:
    """Every stage into `run`, whose config.toml holds `config`; returns the evaluation (as in
    evaluation.json) and the report's path. The last line logged is the wall time of each stage.

    final_beside: where the final agent's input is known before the loop ends (`FinalAgentBeside`),
    train it in a second `irldrive train` process from the loop's last RL step on."""
    from irldrive.eval.evaluate import evaluate_loop, evaluate_run, load_run
    from irldrive.eval.report import loop_figures, write_report

    clock = StageClock()
    with final_agent_beside(config, run, enabled=final_beside) as beside:
        log("[1/5] demonstrations")
        demos = demonstrations(config, run, log=log)
        clock.lap("demonstrations")
        log("[2/5] the IRL loop")
        history = irl_loop(config, demos, run, resume=resume, progress=progress, log=log)
        clock.lap("IRL")
        # What needs no final agent, made while the second process (if any) still trains it.
        log(
            f"[3/5] the expert and the loop's policy on {config.eval.episodes} held-out scenarios; the loop's figures"
        )
        loop = evaluate_loop(Path(run))
        figures = loop_figures(load_run(Path(run)))
        clock.lap("loop evaluation")
        log("[4/5] the final agent")
        if beside is not None:
            beside.finish(history, log=log)
        final_agent(config, history, run, progress=progress, log=log)
        clock.lap("final agent")
    log("[5/5] the final agent's evaluation; the report")
    evaluation = evaluate_run(Path(run), loop=loop)
    log(evaluation_summary(evaluation))
    clock.lap("evaluation")
    report = write_report(Path(run), loop_figure_paths=figures)
    clock.lap("report")
    log(f"time: {clock.summary()}")
    return evaluation, report


class FinalAgentBeside:
    """The final agent trained by a second process, `irldrive train --wait-for-weights`, beside the
    loop's last RL step: with `irl.final_policy = "last"` its reward w(N) is written before RL step N
    trains, and nothing of its run depends on what the loop does after that. The process is the
    command itself (the same program, XLA on one core), so its network is bit-identical to one
    trained after the loop; `final_agent` then reads the finished run back (or continues it from its
    checkpoint if the process failed). A loop that ends before step N (t <= epsilon) never writes
    w(N), and the waiting process is stopped."""

    def __init__(self, process: subprocess.Popen[bytes], weights: Path) -> None:
        self.process, self.weights = process, weights

    @classmethod
    def start(cls, config: ExperimentConfig, run: Path | str) -> FinalAgentBeside | None:
        """The waiting process, or None where it cannot help: no final agent to train, a final policy
        known only once the loop ends, a final agent trained already, or no second core."""
        from irldrive.irl.loop import irl_method
        from irldrive.runfiles import Q_NETWORK_FILE, WEIGHTS_FILE, final_dir, irl_dir, iteration_dir

        run = Path(run)
        folder = final_dir(run)
        weights = iteration_dir(irl_dir(run), config.irl.iterations) / WEIGHTS_FILE
        if not (config.final.retrain and config.irl.final_policy == "last") or _cores() < 2:
            return None
        if irl_method(config).uses_states:  # its reward is a network, not the weights file waited for
            return None
        if (folder / Q_NETWORK_FILE).exists():
            return None
        if (folder / CONFIG_FILE).exists():  # started by an earlier call: continue it
            args = ["--resume"]
        else:  # the command line holds the whole config: the experiment's [final.dqn] and [sim]
            sections = {"dqn": to_dict(config.final.dqn), "sim": config.sim.to_dict()}
            args = ["--wait-for-weights", "--weights", weights.relative_to(run).as_posix()]
            args += [arg for s in table_overrides(sections) for arg in ("--set", s)]
        argv = [sys.executable, "-m", "irldrive.cli", "train", *args]
        argv += ["--out", folder.relative_to(run).as_posix(), "--eval-episodes", "0", "--no-progress"]
        # Its own session: a Ctrl-C reaches this process only, which stops it (`stop`).
        process = subprocess.Popen(
            argv, cwd=run, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
        )
        return cls(process, weights)

    def finish(self, history: IRLHistory, *, log: Log = print) -> None:
        """After the loop: wait for the process where it trains the final agent, else stop it."""
        if history.done < int(self.weights.parent.name):  # ended early: w(N) never came
            self.stop()
            return
        log("final agent: training in a second process since the last RL step began; waiting for it")
        code = self.process.wait()
        if code != 0:
            log(f"final agent: the second process ended with exit code {code}; continuing it here")

    def stop(self) -> None:
        """End the process if it still runs. Training, it is asked as Ctrl-C would (a session writes
        its checkpoint), then terminated after 10 s; still waiting for w(N), it has nothing to keep
        and is terminated at once (a SIGINT that lands while it loads JAX can be lost, docs/commands.md)."""
        if self.process.poll() is not None:
            return
        if not self.weights.exists():
            self.process.terminate()
            self.process.wait()
            return
        self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.terminate()
            self.process.wait()


@contextlib.contextmanager
def final_agent_beside(
    config: ExperimentConfig, run: Path | str, *, enabled: bool = True
) -> Generator[FinalAgentBeside | None]:
    """`FinalAgentBeside.start` (None where it cannot help, or not `enabled`), stopped on the way out."""
    beside = FinalAgentBeside.start(config, run) if enabled else None
    try:
        yield beside
    finally:
        if beside is not None:
            beside.stop()


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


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
