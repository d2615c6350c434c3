"""`irldrive record`: a person drives in a window and the episodes they keep become demonstrations.

    irldrive record --out demos/mine.npz --episodes 10 [--seed S] [--config FILE] [--set sim.f=v]

The arrow keys steer in real time (one step every dt); no key drives straight. When an episode ends
(a collision, or the time limit) the last state stays on screen: K keeps the episode, D throws it
away. Each kept episode is appended to --out at once, the whole file rewritten atomically, so quitting
(Q, Esc, closing the window) or a crash loses nothing kept. Space pauses, R restarts the episode
(throwing it away). If --out already holds recorded episodes, new ones are appended to them; its
`seed` metadata stays that of the first session.
"""

from __future__ import annotations

import argparse
import enum
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from irldrive.data.trajectories import NO_ACTION, Trajectories
from irldrive.errors import UserError
from irldrive.render.realtime import run_in_real_time
from irldrive.render.viewer import Command, Viewer
from irldrive.sim.core import observe, reset, step, step_info
from irldrive.sim.params import SimParams
from irldrive.sim.state import SimState

_step = jax.jit(step, static_argnames="params")
_reset = jax.jit(reset, static_argnames="params")
_observe = jax.jit(observe, static_argnames="params")
_info = jax.jit(step_info, static_argnames="params")

DRIVE_HELP = "arrows steer  |  Space pause  |  R restart  |  Esc quit"
END_HELP = "K keep  |  D discard  |  Esc quit"
SOURCE = "person"


class Phase(enum.Enum):
    DRIVING = "driving"
    ENDED = "ended"
    """The episode is over; waiting for K or D."""
    DONE = "done"
    """As many episodes kept as asked for."""


class _Episode:
    """The states of the episode being driven, as lists of per-state numpy rows."""

    def __init__(self) -> None:
        keys = ("bins", "distances", "ego", "cars", "car_active", "lane", "lateral_offset")
        self.rows: dict[str, list[np.ndarray]] = {k: [] for k in keys}
        self.actions: list[int] = []
        self.collision = False

    def add_state(self, state: SimState, distances: jax.Array, bins: jax.Array, params: SimParams) -> None:
        info = _info(state, params=params)
        for key, value in (
            ("bins", bins),
            ("distances", distances),
            ("ego", info.ego),
            ("cars", info.cars),
            ("car_active", info.car_active),
            ("lane", info.lane),
            ("lateral_offset", info.lateral_offset),
        ):
            self.rows[key].append(np.asarray(value))

    def to_trajectories(self, params: SimParams, seed: int | None) -> Trajectories:
        n = len(self.actions)
        collision = np.zeros(n + 1, bool)
        collision[-1] = self.collision
        dtypes = {"bins": np.int32, "lane": np.int32, "car_active": np.bool_}
        arrays: dict[str, np.ndarray] = {
            k: np.stack(v).astype(dtypes.get(k, np.float32)) for k, v in self.rows.items()
        }
        return Trajectories(
            **arrays,
            actions=np.array([*self.actions, NO_ACTION], np.int32),
            collision=collision,
            episode_lengths=np.array([n], np.int32),
            params=params,
            source=SOURCE,
            seed=seed,
        )


class RecordSession:
    """One person recording: drives episodes and keeps or discards each, written to `out` at once.

    Advanced one frame at a time by `tick()` (keys, one simulator step, drawing); the real-time pace is
    the caller's (`irldrive record` ticks every dt seconds), so tests can tick as fast as they like.
    """

    def __init__(self, viewer: Viewer, params: SimParams, *, out: Path, episodes: int, seed: int) -> None:
        if episodes < 1:
            raise UserError(f"--episodes must be >= 1, got {episodes}")
        self.viewer = viewer
        self.params = params
        self.out = Path(out)
        self.target = episodes
        self.seed = seed
        self.key = jax.random.key(seed)
        self.saved: Trajectories | None = _existing(self.out, params)
        self.previously = 0 if self.saved is None else self.saved.n_episodes
        self.kept = 0
        self.discarded = 0
        self.driven = 0
        self.paused = False
        self.phase = Phase.DRIVING
        self.message = DRIVE_HELP
        self.last_action: int | None = None
        self.new_episode()

    def new_episode(self) -> None:
        """Start driving a fresh random road."""
        self.key, k = jax.random.split(self.key)
        self.state: SimState = _reset(k, params=self.params)
        obs = _observe(self.state, params=self.params)
        self.distances = np.asarray(obs.distances)
        self.episode = _Episode()
        self.episode.add_state(self.state, obs.distances, obs.bins, self.params)
        self.driven += 1
        self.last_action = None
        self.phase = Phase.DRIVING
        self.message = DRIVE_HELP

    def keep(self) -> None:
        """Append the ended episode to the file, rewritten atomically."""
        seed = self.saved.seed if self.saved is not None else self.seed
        new = self.episode.to_trajectories(self.params, seed)
        self.saved = new if self.saved is None else Trajectories.concatenate([self.saved, new])
        self.saved.save(self.out)
        self.kept += 1

    def tick(self) -> bool:
        """One frame. Returns False when the person quits or enough episodes are kept."""
        commands = self.viewer.poll()
        if Command.QUIT in commands:
            return False
        if self.phase is Phase.ENDED:
            decision = next((c for c in commands if c in (Command.KEEP, Command.DISCARD)), None)
            if decision is Command.KEEP:
                self.keep()
            elif decision is Command.DISCARD:
                self.discarded += 1
            if decision is not None:
                if self.kept >= self.target:
                    self.phase = Phase.DONE
                    return False
                self.new_episode()
        elif Command.RESTART in commands:
            self.discarded += bool(self.episode.actions)
            self.new_episode()
        else:
            if commands.count(Command.PAUSE) % 2:
                self.paused = not self.paused
            action = self.viewer.pressed_action()
            if not self.paused:
                self._drive(action)
        self._draw()
        return True

    def _drive(self, action: int) -> None:
        self.key, k = jax.random.split(self.key)
        self.state, out = _step(k, self.state, jnp.int32(action), params=self.params)
        self.distances = np.asarray(out.distances)
        self.episode.actions.append(int(action))
        self.episode.add_state(self.state, out.distances, out.bins, self.params)
        self.last_action = action
        if bool(out.terminated) or bool(out.truncated):
            self.episode.collision = bool(out.terminated)
            t = int(self.state.t)
            ended = f"collision at step {t}" if self.episode.collision else f"time limit ({t} steps)"
            self.message = f"{ended}  |  {END_HELP}"
            self.phase = Phase.ENDED

    def _draw(self) -> None:
        status = "paused" if self.paused and self.phase is Phase.DRIVING else self.message
        caption = f"episode {self.driven}  |  kept {self.kept}/{self.target}  |  {status}"
        self.viewer.draw(self.state, self.distances, action=self.last_action, caption=caption)


def _existing(out: Path, params: SimParams) -> Trajectories | None:
    """The recordings already in `out` (to append to), None if there is no such file."""
    if not out.exists():
        return None
    existing = Trajectories.load(out, params)
    if existing.source != SOURCE:
        raise UserError(f"{out}: holds {existing.source!r} episodes, not recorded ones; choose another --out")
    if existing.params != params:
        raise UserError(f"{out}: was recorded with other simulator parameters; choose another --out")
    return existing


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "record",
        help="drive with the arrow keys and record the episodes you keep (opens a window)",
        description=__doc__.split("\n\n", 2)[2] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--out", type=Path, required=True, help="demonstrations file to write (appended to if present)"
    )
    p.add_argument("--episodes", type=int, default=10, help="episodes to keep (default 10)")
    p.add_argument("--seed", type=int, default=None, help="seed of the roads (default: a new one each run)")
    p.add_argument("--config", type=Path, default=None, help="experiment config whose [sim] to drive in")
    p.add_argument(
        "--set", action="append", default=[], metavar="SECTION.FIELD=VALUE", help="override a config field"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    params = SimParams()
    if args.config is not None or args.set:
        from irldrive.experiment import load_experiment  # pulls in the DQN's config: only when asked

        params = load_experiment(args.config, args.set).sim
    seed = args.seed if args.seed is not None else time.time_ns() % (2**31)
    viewer = Viewer(params, mode="human", title="irldrive record")
    session: RecordSession | None = None
    try:
        session = RecordSession(viewer, params, out=args.out, episodes=args.episodes, seed=seed)
        run_in_real_time(session.tick, params.dt)
    finally:
        viewer.close()
        if session is not None:
            total = session.previously + session.kept
            print(
                f"kept {session.kept}, discarded {session.discarded}; {args.out} holds {total} episode(s)"
                if session.kept or session.previously
                else "kept no episodes; nothing written"
            )
    return 0
