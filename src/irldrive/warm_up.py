"""Compiling the experiment's later programs ahead, on another core, while the IRL loop runs.

`irldrive reproduce` runs the loop's RL steps, trains the final agent (`irldrive.irl.final_agent`)
with a DQN configured unlike the loop's, then evaluates and draws on roads and batch sizes the loop
never used: on a fresh machine each of those programs is compiled when first called, about two
minutes in all, one after the other on the run's one XLA core. `start_warm_up` instead spawns a
process on the next core of the affinity mask that runs the same programs once on throwaway inputs
(one chunk of the RL step's and of the final agent's DQN sessions, with their validation; the
rollouts that estimate mu(i); the expert's and a random network's rollouts on the held-out and the
figure scenarios, with the evaluation's metrics), so that they land in JAX's persistent compilation
cache (`irldrive.jaxcache`) and the run loads them from there. The process writes nothing but that
cache and changes no result; it is skipped when the cache is off or XLA has every core already.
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
import multiprocessing
import multiprocessing.process
import os

import jax
import numpy as np

from irldrive import jaxcache
from irldrive.cpu_threads import limit_xla_threads, xla_threads
from irldrive.experiment import ExperimentConfig
from irldrive.rl.config import DQNConfig


def start_warm_up(config: ExperimentConfig) -> multiprocessing.process.BaseProcess | None:
    """Start the warm-up process (module docstring), or None when it would not help. Nothing waits
    for it: a program the run reaches first it compiles itself; `stop` it when the run is done."""
    threads = xla_threads()
    if jaxcache.cache_dir() is None or threads is None or len(_cores()) < 2 * threads:
        return None
    process = multiprocessing.get_context("spawn").Process(
        target=_warm_up, args=(config, threads), name="irldrive-warm-up", daemon=True
    )
    process.start()
    return process


def _cores() -> set[int]:
    return os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()


def _warm_up(config: ExperimentConfig, threads: int) -> None:
    """The process: XLA on the cores after the parent's, the persistent cache on, the programs run.
    Quiet whatever happens: it is an optimisation, and the run reports any error itself."""
    with contextlib.suppress(Exception, KeyboardInterrupt):
        limit_xla_threads(threads, offset=threads)
        jaxcache.enable_compilation_cache()
        _loop_programs(config)
        if config.final.retrain:
            _final_agent_programs(config)
        _evaluation_programs(config)


def _one_chunk_session(dqn: DQNConfig, config: ExperimentConfig) -> None:
    """A session of one chunk of `dqn`: its training chunk, and its validation (epsilon decays within)."""
    from irldrive.rl.session import train

    one_chunk = dataclasses.replace(dqn, total_steps=dqn.chunk_iterations * dqn.n_envs)
    train(one_chunk, np.ones(config.sim.n_features, np.float32), config.sim)


def _loop_programs(config: ExperimentConfig) -> None:
    """The RL step's session (the first long compilation the loop meets, after iteration 0, which the
    warm-up cannot overtake) and the rollouts that estimate mu(i)."""
    from irldrive.rl.policy import rollout_greedy
    from irldrive.rl.state import init_train_state
    from irldrive.sim.scenarios import random_scenarios

    _one_chunk_session(config.dqn, config)
    k_init, k_run = jax.random.split(jax.random.key(0))
    roads = random_scenarios(k_init, config.irl.mu_episodes, config.sim)
    rollout_greedy(init_train_state(config.dqn, config.sim).online, k_run, roads, config.sim)


def _final_agent_programs(config: ExperimentConfig) -> None:
    _one_chunk_session(config.final.dqn, config)


def _evaluation_programs(config: ExperimentConfig) -> None:
    from irldrive.data.feature_expectations import feature_expectations_from_batch
    from irldrive.eval.evaluate import driving_metrics, figure_scenarios, held_out_scenarios
    from irldrive.experts.scripted import scripted_policy
    from irldrive.rl.policy import rollout_greedy
    from irldrive.rl.state import init_train_state
    from irldrive.sim.collision_sight import struck_car_views
    from irldrive.sim.rollout import rollout_episodes

    network = init_train_state(config.dqn, config.sim).online  # the shapes of every agent's network
    expert = scripted_policy(config.demos.expert, config.sim)
    key, initial = held_out_scenarios(config)
    for batch in (
        rollout_episodes(expert, key, initial, config.sim),
        rollout_greedy(network, key, initial, config.sim),
    ):
        driving_metrics(batch, config, views=struck_car_views(batch, config.sim))
        feature_expectations_from_batch(
            batch,
            gamma=config.dqn.gamma,
            n_bins=config.sim.n_bins,
            absorbing=config.dqn.absorbing_collisions,
        )
    figure_key, figure_roads = figure_scenarios(config)
    rollout_episodes(expert, figure_key, figure_roads, config.sim)
    rollout_greedy(network, figure_key, figure_roads, config.sim)


def stop(process: multiprocessing.process.BaseProcess | None) -> None:
    """End the warm-up process if it is still running (a resumed run that had little left to do)."""
    if process is not None:
        if process.is_alive():
            process.terminate()
        process.join()
