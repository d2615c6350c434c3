"""Compiling the experiment's later programs ahead, on another core, while the IRL loop runs.

`irldrive reproduce` runs the loop's RL steps, trains the final agent (`irldrive.irl.final_agent`)
with a DQN configured unlike the loop's, then evaluates and draws on roads and batch sizes the loop
never used: on a fresh machine each of those programs is compiled when first called, about two
minutes in all, one after the other on the run's one XLA core. `start_warm_up` instead spawns a
process on the next core of the affinity mask that runs the same programs once on throwaway inputs
(one chunk of the RL step's and of the final agent's DQN sessions, with their validation; the
greedy rollouts that estimate mu(i), whose program every greedy rollout of the run shares; the
expert's rollouts on the held-out and the figure scenarios, compiled without being run, since 200 of
its episodes take longer to run than to compile, and the evaluation's metrics), so that they land in
JAX's persistent compilation cache (`irldrive.jaxcache`) and the run loads them from there. The
process writes nothing but that cache and changes no result; it is skipped when the cache is off,
XLA has every core already, or IRLDRIVE_HELPERS is "off". When the final agent starts training in its own
process (`irldrive.irl.final_ahead`), `make_room` asks this one to end after its current program:
that process needs the core more, and the run, which then waits for it, compiles what is left.
Measured on a 2-core AMD EPYC (2026-12-17, `irldrive reproduce` on an empty cache, one run each, the
machine's speed varying by 10-20 s between runs): 4m34s without it, 3m29s with the final agent's and
the evaluation's programs warmed, 3m12s with the RL step's too; with a warm cache 2m21s. Once no
step ran operation by operation any more (`tests/test_compilation.py`): 2m35s-3m01s on an empty
cache, 2m30s-2m47s on a warm one, where the process changes nothing measurable (2m45s without it,
2m47s with it, one run each).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import multiprocessing.process
import os
from collections.abc import Callable
from multiprocessing.synchronize import Event as EventType
from typing import Any

import jax
import numpy as np

from irldrive import jaxcache
from irldrive.cpu_threads import helpers_allowed, limit_xla_threads, spare_cores, xla_threads
from irldrive.experiment import ExperimentConfig
from irldrive.helper_process import spawn_context, start_helper
from irldrive.rl.config import DQNConfig


@dataclasses.dataclass(frozen=True)
class WarmUp:
    """The warm-up process and the event that asks it to stop after its current program."""

    process: multiprocessing.process.BaseProcess
    enough: EventType


def start_warm_up(config: ExperimentConfig) -> WarmUp | None:
    """Start the warm-up process (module docstring), or None when it would not help. Nothing waits
    for it: a program the run reaches first it compiles itself; `stop` it when the run is done."""
    threads = xla_threads()
    if jaxcache.cache_dir() is None or not helpers_allowed() or not spare_cores(threads):
        return None
    enough = spawn_context().Event()
    # It never accepts interrupts: a Ctrl-C reaches the run, which `stop`s this process.
    process = start_helper(_warm_up, (config, threads, enough), name="irldrive-warm-up")
    return WarmUp(process, enough)


def make_room(warm_up: WarmUp | None) -> None:
    """Ask the process to end after the program it is compiling, and lower its priority meanwhile:
    the final agent's process (`irldrive.irl.final_ahead`) needs the core more, and the run, which
    then waits for that process, has the time to compile the evaluation's programs itself. (Not
    terminated: killed while it writes a program into the cache, it would leave a broken entry.)"""
    if warm_up is None:
        return
    warm_up.enough.set()
    if warm_up.process.pid is not None and hasattr(os, "setpriority"):
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, warm_up.process.pid, 19)


def _warm_up(config: ExperimentConfig, threads: int, enough: EventType) -> None:
    """The process: XLA on the cores after the parent's, the persistent cache on, the programs run
    until `enough` is set. Quiet whatever happens: it is an optimisation, and the run reports any
    error itself. It ignores SIGINT (`irldrive.helper_process`): on a Ctrl-C the run `stop`s it."""
    with contextlib.suppress(Exception):
        limit_xla_threads(threads, offset=threads)
        jaxcache.enable_compilation_cache()
        steps: list[Callable[[], Any]] = [functools.partial(_loop_programs, config)]
        if config.final.retrain:
            steps.append(functools.partial(_final_agent_programs, config))
        for step in [*steps, *_evaluation_programs(config)]:
            if enough.is_set():
                return
            step()


def _one_chunk_session(dqn: DQNConfig, config: ExperimentConfig) -> Any:
    """A session of one chunk of `dqn`: its training chunk, and its validation (epsilon decays within).
    Returns its network."""
    from irldrive.rl.session import train

    one_chunk = dataclasses.replace(dqn, total_steps=dqn.chunk_iterations * dqn.n_envs)
    return train(one_chunk, np.ones(config.sim.n_features, np.float32), config.sim).q_network


def _loop_programs(config: ExperimentConfig) -> None:
    """The RL step's session (the first long compilation the loop meets, after iteration 0, which the
    warm-up cannot overtake) and the rollouts that estimate mu(i)."""
    from irldrive.eval.rollouts import rollout_greedy
    from irldrive.sim.scenarios import random_scenarios

    network = _one_chunk_session(config.dqn, config)
    k_init, k_run = jax.random.split(jax.random.key(0))
    roads = random_scenarios(k_init, config.irl.mu_episodes, config.sim)
    rollout_greedy(network, k_run, roads, config.sim)


def _final_agent_programs(config: ExperimentConfig) -> None:
    _one_chunk_session(config.final.dqn, config)


def _evaluation_programs(config: ExperimentConfig) -> list[Callable[[], None]]:
    """The evaluation's and the report's programs, as steps (`make_room` can stop between them)."""
    from irldrive.data.feature_expectations import feature_expectations_from_batch
    from irldrive.eval.evaluate import driving_metrics, figure_scenarios, held_out_scenarios
    from irldrive.experts.scripted import scripted_policy
    from irldrive.sim.collision_sight import struck_car_views
    from irldrive.sim.rollout import rollout_episodes

    def expert() -> Any:
        return scripted_policy(config.demos.expert, config.sim)

    def metrics(batch: Any) -> None:
        driving_metrics(batch, config, views=struck_car_views(batch, config.sim))
        feature_expectations_from_batch(
            batch,
            gamma=config.dqn.gamma,
            n_bins=config.sim.n_bins,
        )

    def held_out_expert() -> None:
        # compiled, not run (200 of the expert's episodes take longer to run than to compile); its
        # metrics' programs compiled on zeros of the batch's shapes
        lowered = rollout_episodes.lower(expert(), *held_out_scenarios(config), config.sim)
        lowered.compile()
        metrics(jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), lowered.out_info))

    def figure_expert() -> None:
        rollout_episodes.lower(expert(), *figure_scenarios(config), config.sim).compile()

    # The agents' rollouts share the program of the loop's mu estimates (`ROLLOUT_BATCH`), and their
    # metrics the expert's (the same shapes).
    return [held_out_expert, figure_expert]


def stop(warm_up: WarmUp | None) -> None:
    """End the warm-up process if it is still running (a resumed run that had little left to do):
    asked first, so that it ends between programs, then terminated after 2 s."""
    if warm_up is None:
        return
    warm_up.enough.set()
    warm_up.process.join(timeout=2.0)
    if warm_up.process.is_alive():
        warm_up.process.terminate()
    warm_up.process.join()
