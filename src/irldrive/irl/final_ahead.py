"""The final agent trained ahead, in a second process, beside the loop's last RL step and the evaluation.

The final agent (`irldrive.irl.final_agent`) is a fresh DQN session on w(N), the reward of the loop's
last RL step (`irl.final_policy = "last"`), and w(N) is written before that step trains. Nothing of
the session depends on what the loop does after that, so `FinalAgentAhead.on_rl_step` (the loop's
`on_rl_step` hook) starts a process at step N - 1 (loading Python and JAX takes seconds) that waits
until step N begins and then trains the session, with XLA on the next core of the affinity mask, as
`irldrive.warm_up` does; meanwhile this process trains RL step N, estimates mu(N), and (`irldrive
reproduce`) evaluates the expert and the loop's policy and draws the loop's figures. `finish` then
waits for the process, showing the session's progress from its metrics.jsonl, and reads the session
back through `train_final_agent`, which continues it here from its checkpoint if the process did not
finish (killed, or failed: the error then comes from this process, as a run without the second
process would give it).

The session is the same program on the same inputs on one XLA thread wherever it runs, so its
network is bit-identical to the one trained after the loop (tested; the paper run's networks,
metrics and evaluation.json too). On a 2-core AMD EPYC (2026-12-17) `irldrive reproduce` with the
compilation cache filled took 2m08s-2m20s against 2m56s in one process (`IRLDRIVE_HELPERS=off`, at
the machine's slower speed), and 2m35s-2m55s on a fresh machine against 2m35s-3m16s before.

It runs only where it cannot change a result and has a core to run on: the final agent is trained
(`final.retrain`) on the last RL step's reward, the loop runs all its iterations (a loop that stops
on epsilon never calls the hook for the last one, and the waiting process is ended), XLA runs on at
most half of the process's cores (`irldrive.cpu_threads`), and IRLDRIVE_HELPERS is not "off".
"""

from __future__ import annotations

import contextlib
import multiprocessing.process
import os
import signal
import sys
from collections.abc import Callable
from multiprocessing.synchronize import Event as EventType
from pathlib import Path

from irldrive import jaxcache
from irldrive.cpu_threads import helpers_allowed, limit_xla_threads, spare_cores, xla_threads
from irldrive.experiment import ExperimentConfig
from irldrive.helper_process import accept_interrupts, spawn_context, start_helper
from irldrive.irl.final_agent import final_rl_dir, train_final_agent, train_final_session
from irldrive.irl.loop import IRLHistory
from irldrive.rl.monitor import METRICS_FILE, read_metrics
from irldrive.rl.network import QNetwork
from irldrive.rl.session import training_bar
from irldrive.runfiles import Q_NETWORK_FILE


class FinalAgentAhead:
    """Trains the final agent's session in a second process from the loop's last RL step on."""

    def __init__(
        self, config: ExperimentConfig, out: Path, *, on_start: Callable[[], None] | None = None
    ) -> None:
        """on_start: called when the session starts (`irldrive.warm_up.make_room`)."""
        self.config, self.out = config, Path(out)
        self._on_start = on_start
        self._process: multiprocessing.process.BaseProcess | None = None
        self._go: EventType | None = None
        self._training = False
        irl = config.irl
        self._enabled = (
            config.final.retrain
            and irl.final_policy == "last"
            and irl.method != "mwal"
            and helpers_allowed()
            and spare_cores(xla_threads())
        )

    @property
    def enabled(self) -> bool:
        """Whether the last RL step starts the session (the module docstring's conditions)."""
        return self._enabled

    @property
    def started(self) -> bool:
        """Whether the session was started and not yet finished or stopped (it may have ended)."""
        return self._training

    def on_rl_step(self, i: int) -> None:
        """The loop's hook: at the last RL step but one, start the process (its Python and JAX take a
        few seconds to load), and at the last, start the session there."""
        last = self.config.irl.iterations
        if not self._enabled or i < last - 1 or self._training:
            return
        if (final_rl_dir(self.out) / Q_NETWORK_FILE).exists():
            return  # trained already (a resumed run)
        if self._process is None:
            self._go = spawn_context().Event()
            self._process = start_helper(
                _train_ahead,
                (self.config, self.out, last, xla_threads(), self._go),
                name="irldrive-final-agent",
            )
        if i == last:
            assert self._go is not None
            self._go.set()
            self._training = True
            if self._on_start is not None:
                self._on_start()

    def finish(
        self, history: IRLHistory, *, progress: bool = True, log: Callable[[str], None] = print
    ) -> QNetwork:
        """`train_final_agent(config, history, out)`, after waiting for the session if it runs."""
        if not self._training:
            self.stop()  # a process that waits for a last RL step that did not come
        elif self._process is not None:
            self._wait(progress)
            code = self._process.exitcode
            self._process, self._training = None, False
            if code != 0:
                log(f"final agent: its second process ended with exit code {code}; continuing it here")
        return train_final_agent(self.config, history, self.out, progress=progress, log=log)

    def _wait(self, progress: bool) -> None:
        assert self._process is not None
        dqn = self.config.final.dqn
        log_path = final_rl_dir(self.out) / METRICS_FILE
        bar = training_bar(progress, total=dqn.session_iterations() * dqn.n_envs, done=0)
        shown = 0
        try:
            while self._process.is_alive():
                self._process.join(timeout=0.5)
                if bar is not None and log_path.exists():
                    records = read_metrics(log_path)
                    if records and records[-1]["env_steps"] != shown:
                        shown = records[-1]["env_steps"]
                        bar.advance(records[-1])
        finally:
            if bar is not None:
                bar.stop()

    def stop(self) -> None:
        """End the process if it still runs (this process was interrupted or failed): a session is
        interrupted as Ctrl-C would (it writes its checkpoint, so `--resume` continues it) and
        terminated after 10 s; a process still waiting for the last RL step, which holds nothing, is
        terminated at once."""
        if self._process is None:
            return
        if not self._training:
            self._process.terminate()
        elif self._process.is_alive() and self._process.pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self._process.pid, signal.SIGINT)
        self._process.join(timeout=10.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join()
        self._process, self._training = None, False


def _train_ahead(config: ExperimentConfig, out: Path, i: int, threads: int | None, go: EventType) -> None:
    """The process: loaded, it waits for `go`, then trains the final agent's session on the reward
    of iteration i, quietly; any failure is left to the parent, which continues the session from its
    checkpoint and reports the error itself. Started with SIGINT ignored (`irldrive.helper_process`),
    it takes interrupts from here on."""
    try:
        accept_interrupts()
        limit_xla_threads(threads, offset=threads or 0)
        jaxcache.enable_compilation_cache()
        go.wait()
        train_final_session(config, out, i, progress=False, log=lambda _: None)
    except KeyboardInterrupt:
        sys.exit(130)  # stopped; a session writes its checkpoint first
    except Exception:
        sys.exit(1)
