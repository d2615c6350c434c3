"""`irldrive play runs/x`: the greedy policy of a trained run drives in a window, in real time.

Space pauses, R restarts, Esc, Q or closing the window quits. After a collision or the time limit the
last state stays on screen for a second, then a new episode starts (the same fixed scenario with
--scenario, otherwise a new random road). The caption shows the Q-value of each action.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.commands.drive import episode_end
from irldrive.render.realtime import run_in_real_time
from irldrive.render.viewer import Command, Viewer
from irldrive.rl.network import QNetwork
from irldrive.sim.core import observe, reset, step
from irldrive.sim.params import SimParams
from irldrive.sim.scenarios import SCENARIO_NAMES, fixed_scenario
from irldrive.sim.state import SimState

_step = jax.jit(step, static_argnames="params")
_reset = jax.jit(reset, static_argnames="params")
_observe = jax.jit(observe, static_argnames="params")
_q_values = jax.jit(lambda q, bins: q.q_values_from_bins(bins))

HELP_LINE = "Space pause  |  R restart  |  Esc quit"


class PlaySession:
    """The greedy policy at the wheel, advanced one frame at a time by `tick()` (the caller paces it)."""

    def __init__(
        self, viewer: Viewer, q: QNetwork, params: SimParams, *, seed: int, scenario: str | None = None
    ) -> None:
        self.viewer, self.q, self.params, self.scenario = viewer, q, params, scenario
        self.key = jax.random.key(seed)
        self.episode = 0
        self.collisions = 0
        self.paused = False
        self.message = HELP_LINE
        self._hold = 0
        self.new_episode()

    def new_episode(self) -> None:
        self.key, k = jax.random.split(self.key)
        self.state: SimState = (
            fixed_scenario(self.scenario, self.params) if self.scenario else _reset(k, params=self.params)
        )
        obs = _observe(self.state, params=self.params)
        self.distances, self.bins = np.asarray(obs.distances), obs.bins
        self.episode += 1
        self.last_action: int | None = None
        self._hold = 0

    def tick(self) -> bool:
        """One frame: keys, one greedy step (unless paused or holding an ended episode), draw.
        Returns False when the person quits."""
        commands = self.viewer.poll()
        if Command.QUIT in commands:
            return False
        if Command.RESTART in commands:
            self.new_episode()
        if commands.count(Command.PAUSE) % 2:
            self.paused = not self.paused
        q = np.asarray(_q_values(self.q, self.bins))
        if self._hold > 0:
            self._hold -= 1
            if self._hold == 0:
                self.new_episode()
        elif not self.paused:
            action = int(np.argmax(q))
            self.key, k = jax.random.split(self.key)
            self.state, out = _step(k, self.state, jnp.int32(action), params=self.params)
            self.distances, self.bins = np.asarray(out.distances), out.bins
            self.last_action = action
            if bool(out.terminated) or bool(out.truncated):
                self.collisions += bool(out.terminated)
                self.message, self._hold = episode_end(
                    bool(out.terminated), int(self.state.t), self.params.dt
                )
            else:
                self.message = HELP_LINE
        values = f"Q straight {q[0]:.2f} left {q[1]:.2f} right {q[2]:.2f}"
        status = "paused" if self.paused else self.message
        caption = f"episode {self.episode}  |  {values}  |  {status}"
        self.viewer.draw(self.state, self.distances, action=self.last_action, caption=caption)
        return True


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "play",
        help="watch the greedy policy of a trained run drive (opens a window)",
        description=f"The greedy policy of a trained run drives in real time. Keys: {HELP_LINE}.",
    )
    p.add_argument("run_dir", type=Path, help="the directory of a trained run (runs/x)")
    p.add_argument("--seed", type=int, default=None, help="seed of the roads (default: a new one each run)")
    p.add_argument(
        "--scenario", choices=SCENARIO_NAMES, default=None, help="always start from this situation"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from irldrive.eval.rollouts import load_run_network

    q, params = load_run_network(args.run_dir)
    seed = args.seed if args.seed is not None else time.time_ns() % (2**31)
    viewer = Viewer(params, mode="human", title=f"irldrive play {args.run_dir}")
    try:
        session = PlaySession(viewer, q, params, seed=seed, scenario=args.scenario)
        run_in_real_time(session.tick, params.dt)
    finally:
        viewer.close()
    print(f"seed {seed}: {session.episode} episode(s), {session.collisions} collision(s)")
    return 0
