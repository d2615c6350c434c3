"""`irldrive drive`: a person drives the red car in a window, in real time (one step per dt).

Left / right arrow steer, no key drives straight; Space pauses, R restarts, Esc, Q or closing the window
quits. After a collision (or the time limit) the last state stays on screen for a second, then a new
episode starts: the same fixed scenario again with --scenario, otherwise a new random road.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.render.realtime import run_in_real_time
from irldrive.render.viewer import Command, Viewer
from irldrive.sim.core import observe, reset, step
from irldrive.sim.params import SimParams
from irldrive.sim.scenarios import SCENARIO_NAMES, fixed_scenario
from irldrive.sim.state import SimState

_step = jax.jit(step, static_argnames="params")
_reset = jax.jit(reset, static_argnames="params")
_observe = jax.jit(observe, static_argnames="params")

HELP_LINE = "arrows steer  |  Space pause  |  R restart  |  Esc quit"


def episode_end(collided: bool, t: int, dt: float) -> tuple[str, int]:
    """The caption shown when an episode ends after t steps, and the frames (1 s) it stays on screen."""
    reason = f"collision at step {t}" if collided else f"time limit ({t} steps)"
    return f"{reason}  |  new episode in 1 s", max(1, round(1.0 / dt))


class DriveSession:
    """One person at the wheel: the road, its sensor readings and the episode count, advanced one frame
    at a time by `tick()` (which reads the viewer's keys, steps the simulator and draws). The real-time
    pace is the caller's (`irldrive drive` ticks every dt seconds), so tests can tick as fast as they like.
    """

    def __init__(self, viewer: Viewer, params: SimParams, *, seed: int, scenario: str | None = None) -> None:
        self.viewer = viewer
        self.params = params
        self.scenario = scenario
        self.key = jax.random.key(seed)
        self.episode = 0
        self.collisions = 0
        self.paused = False
        self.last_action: int | None = None
        self.message = HELP_LINE
        self._hold = 0  # frames left showing an ended episode before the next starts
        self.new_episode()

    def new_episode(self) -> None:
        """Start the next episode: the fixed scenario, or a random road."""
        self.key, k = jax.random.split(self.key)
        self.state: SimState = (
            fixed_scenario(self.scenario, self.params) if self.scenario else _reset(k, params=self.params)
        )
        self.distances = np.asarray(_observe(self.state, params=self.params).distances)
        self.episode += 1
        self.last_action = None
        self._hold = 0

    def tick(self) -> bool:
        """One frame: handle the keys, take one step with the steering keys held now (unless paused or
        showing an ended episode), draw. Returns False when the person quits."""
        commands = self.viewer.poll()
        if Command.QUIT in commands:
            return False
        if Command.RESTART in commands:
            self.new_episode()
            self.message = HELP_LINE
        if commands.count(Command.PAUSE) % 2:
            self.paused = not self.paused
        action = self.viewer.pressed_action()
        if self._hold > 0:
            self._hold -= 1
            if self._hold == 0:
                self.new_episode()
        elif not self.paused:
            self.key, k = jax.random.split(self.key)
            self.state, out = _step(k, self.state, jnp.int32(action), params=self.params)
            self.distances = np.asarray(out.distances)
            self.last_action = action
            if bool(out.terminated) or bool(out.truncated):
                self.collisions += bool(out.terminated)
                self.message, self._hold = episode_end(
                    bool(out.terminated), int(self.state.t), self.params.dt
                )
            else:
                self.message = HELP_LINE
        caption = f"episode {self.episode}  |  " + ("paused" if self.paused else self.message)
        self.viewer.draw(self.state, self.distances, action=self.last_action, caption=caption)
        return True


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "drive",
        help="drive the red car yourself with the arrow keys (opens a window)",
        description=f"Drive in real time, one step every dt seconds. Keys: {HELP_LINE}.",
    )
    p.add_argument("--seed", type=int, default=None, help="seed of the roads (default: a new one each run)")
    p.add_argument(
        "--scenario", choices=SCENARIO_NAMES, default=None, help="always start from this situation"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    params = SimParams()
    seed = args.seed if args.seed is not None else time.time_ns() % (2**31)
    viewer = Viewer(params, mode="human", title="irldrive drive")
    try:
        session = DriveSession(viewer, params, seed=seed, scenario=args.scenario)
        run_in_real_time(session.tick, params.dt)
    finally:
        viewer.close()
    print(f"seed {seed}: {session.episode} episode(s), {session.collisions} collision(s)")
    return 0
