"""Few programs per step: code run outside `jax.jit` executes operation by operation, each one its
own XLA program compiled once per process (a tenth of a second apiece on a small CPU), which once
cost a cold `irldrive reproduce` several hundred compilations. These tests count the compilations
(persistent-cache hits included) of the steps that used to run op by op."""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import jax
import numpy as np

from irldrive.eval import rollouts
from irldrive.eval.collisions import struck_car
from irldrive.rl.config import DQNConfig
from irldrive.rl.dqn import init_train_state
from irldrive.rl.network import init_q_network
from irldrive.sim.core import reset
from irldrive.sim.dense_traffic import harder_traffic
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import random_policy, rollout_episodes
from irldrive.sim.scenarios import random_scenarios


class _Compilations(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.programs: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        message = record.getMessage()
        if message.startswith("Compiling "):
            self.programs.append(message.split(" with ")[0].removeprefix("Compiling "))


@contextmanager
def compilations() -> Iterator[list[str]]:
    """The names of the programs compiled (or read from the persistent cache) inside the block."""
    handler = _Compilations()
    logger = logging.getLogger("jax")
    logger.addHandler(handler)
    try:
        with jax.log_compiles(True):
            yield handler.programs
    finally:
        logger.removeHandler(handler)


def _count(fn: Callable[[], object]) -> list[str]:
    with compilations() as programs:
        jax.block_until_ready(fn())
    return programs


def test_random_scenarios_is_one_program() -> None:
    params = SimParams(max_cars=1)  # a shape no other test compiles
    programs = _count(lambda: random_scenarios(jax.random.key(0), 11, params))
    assert programs.count("jit(_random_scenarios)") == 1
    assert len(programs) <= 4, programs  # with the key's own small programs
    assert _count(lambda: random_scenarios(jax.random.key(1), 11, params)) == []


def test_worlds_that_differ_only_in_data_fields_share_one_program_and_draw_their_own_roads() -> None:
    base = SimParams(max_cars=1, max_steps=12)  # the shape of the test above
    worlds = [base, harder_traffic(base), dataclasses.replace(base, lane_width=4.5)]
    with compilations() as programs:
        for params in worlds:
            roads = random_scenarios(jax.random.key(3), 64, params)
            jax.block_until_ready(rollout_episodes(random_policy, jax.random.key(4), roads, params))
    assert programs.count("jit(_random_scenarios)") <= 1 and programs.count("jit(rollout_episodes)") <= 1
    # Each world's roads are those of the simulator compiled for that world alone.
    for params in worlds[1:]:
        alone = jax.jit(lambda k, p=params: jax.vmap(lambda r: reset(r, p))(jax.random.split(k, 64)))
        for got, want in zip(
            random_scenarios(jax.random.key(3), 64, params), alone(jax.random.key(3)), strict=True
        ):
            np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    wide = random_scenarios(jax.random.key(3), 64, worlds[2])
    assert set(np.round(np.asarray(wide.ego_y), 4)) <= {2.25, 6.75, 11.25}  # the centres of 4.5 m lanes


def test_a_fresh_session_state_is_a_handful_of_programs() -> None:
    # Op by op it was about 150 (the roads' resets, the sensors, the empty buffers).
    config = DQNConfig(hidden=(24, 24), n_envs=5, buffer_size=96, batch_size=8, learning_starts=30)
    programs = _count(lambda: init_train_state(config, SimParams(max_cars=1)))
    assert len(programs) <= 12, programs
    assert _count(lambda: init_train_state(config, SimParams(max_cars=1))) == []


def test_classifying_collisions_is_one_program_per_batch_shape() -> None:
    rng = np.random.default_rng(0)
    k, n = 7, 3
    ego = np.stack([rng.uniform(0, 50, k), rng.uniform(0, 12, k), rng.uniform(-0.3, 0.3, k)], -1)
    cars = np.concatenate(
        [rng.uniform(0, 50, (k, n, 1)), rng.uniform(0, 12, (k, n, 1)), np.zeros((k, n, 3))], -1
    )
    active = np.ones((k, n), bool)
    programs = _count(lambda: struck_car(ego.astype(np.float32), cars.astype(np.float32), active, 4.5, 1.8))
    assert len(programs) <= 1, programs


def test_padding_a_greedy_rollout_compiles_nothing_but_the_rollout(monkeypatch) -> None:
    """The padding of `rollout_greedy`'s roads runs on the host; on the device it was about 45
    one-operation programs per batch size (a slice and a concatenation per state field)."""
    monkeypatch.setattr(rollouts, "ROLLOUT_BATCH", 8)
    params = SimParams(max_cars=1, max_steps=20)  # a shape no other test compiles
    net = init_q_network(jax.random.key(0), n_features=208, n_actions=3, hidden=(8,), n_bins=16)
    roads = random_scenarios(jax.random.key(1), 5, params)
    programs = _count(lambda: rollouts.rollout_greedy(net, jax.random.key(2), roads, params))
    assert len(programs) <= 3, programs  # the rollout, with the key's own small programs
