"""`irldrive render`: one episode of a policy, drawn headless to an animated GIF and a PNG of its path.

irldrive render --policy scripted --out episode.gif [--seed 0] [--scenario car_ahead] [--steps 300]
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from irldrive.errors import UserError
from irldrive.render.drawing import car_track_segments, save_figure, trajectory_figure
from irldrive.render.gif import to_palette_image, write_gif
from irldrive.render.viewer import Viewer, scenes_from_episode
from irldrive.sim.core import reset
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch, rollout_episodes
from irldrive.sim.scenarios import SCENARIO_NAMES, fixed_scenario, stack_states


@dataclass(frozen=True)
class RenderedEpisode:
    """What render_episode wrote."""

    gif: Path
    """The animated GIF, one frame per state s_0 .. s_length."""
    png: Path
    """The whole path on the road."""
    length: int
    """Steps in the episode."""
    collision: bool
    """Whether it ended in a collision."""


def run_episode(
    policy_spec: str, *, seed: int, scenario: str | None, steps: int | None
) -> tuple[EpisodeBatch, SimParams]:
    """One episode of the policy `policy_spec` (see irldrive.policies.resolve_policy) on one road: from
    the named fixed scenario, or a random road drawn from `seed`; cut at `steps` steps if given.
    Returns the rollout (numpy arrays, one road) and the simulator parameters it ran with."""
    from irldrive.policies import resolve_policy  # the learned policies pull in the DQN's modules

    policy, params = resolve_policy(policy_spec, SimParams())
    if steps is not None:
        if steps < 1:
            raise UserError(f"--steps must be >= 1, got {steps}")
        params = dataclasses.replace(params, max_steps=steps)
    k_init, k_roll = jax.random.split(jax.random.key(seed))
    try:
        initial = fixed_scenario(scenario, params) if scenario else reset(k_init, params)
    except ValueError as e:
        raise UserError(f"--scenario {scenario}: {e}") from e
    batch = rollout_episodes(policy, k_roll, stack_states([initial]), params)
    return jax.device_get(batch), params


def render_episode(
    policy_spec: str,
    *,
    gif_path: Path,
    png_path: Path,
    seed: int = 0,
    scenario: str | None = None,
    steps: int | None = None,
    fps: float | None = None,
    console: Console | None = None,
) -> RenderedEpisode:
    """Run one episode (as run_episode) and draw it: every state through the Viewer into the GIF (at
    fps frames per second, default real time 1 / dt), and the whole path on the road into the PNG."""
    console = console or Console(stderr=True)
    with console.status(f"running one episode of policy {policy_spec!r} (compiling the rollout)"):
        batch, params = run_episode(policy_spec, seed=seed, scenario=scenario, steps=steps)
    length, collision = int(batch.length[0]), bool(batch.collision[0])
    scenes = scenes_from_episode(batch, 0)
    name = Path(policy_spec).name if Path(policy_spec).is_dir() else policy_spec
    caption = f"policy {name}  |  seed {seed}" + (f"  |  {scenario}" if scenario else "")
    images = []
    viewer = Viewer(params, mode="rgb_array")
    progress = Progress(
        TextColumn("drawing frames"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    )
    try:
        with progress:
            task = progress.add_task("frames", total=len(scenes), rate="")
            for t, scene in enumerate(scenes):
                last = t == length
                action = None if last else int(batch.actions[0, t])
                end = ("  |  collision" if collision else "  |  time limit") if last else ""
                frame = viewer.draw(scene, batch.distances[0, t], action=action, caption=caption + end)
                assert frame is not None  # rgb_array mode always returns the frame
                images.append(to_palette_image(frame))  # 1 byte per pixel from here on
                speed = progress.tasks[0].speed
                progress.update(task, advance=1, rate=f"{speed:.0f} frames/s" if speed else "")
    finally:
        viewer.close()
    write_gif(gif_path, images, fps=fps if fps is not None else 1.0 / params.dt)
    valid = np.asarray(batch.valid[0])
    ego_xy = np.asarray(batch.ego[0, valid, :2])
    cars = np.asarray(batch.cars[0, 0, :, :2])[np.asarray(batch.car_active[0, 0])]
    cars_end = np.asarray(batch.cars[0, length, :, :2])[np.asarray(batch.car_active[0, length])]
    tracks = car_track_segments(batch.cars[0, valid, :, :2], batch.car_active[0, valid])
    outcome = f"collision after {length} steps" if collision else f"{length} steps, no collision"
    fig = trajectory_figure(
        params,
        [ego_xy],
        [f"agent ({name})"],
        cars=cars,
        cars_end=cars_end,
        car_tracks=tracks,
        crash_at=(float(ego_xy[-1, 0]), float(ego_xy[-1, 1])) if collision else None,
        title=f"{caption}  |  {outcome}",
    )
    save_figure(fig, png_path)
    return RenderedEpisode(gif=Path(gif_path), png=Path(png_path), length=length, collision=collision)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "render",
        help="draw one episode of a policy to an animated GIF and a PNG (no screen needed)",
        description="Run one episode of a policy and write it as an animated GIF (the viewer's frames, "
        "headless) and a PNG of its path on the road.",
    )
    p.add_argument(
        "--policy", required=True, help="random, straight, scripted, or the directory of a trained run"
    )
    p.add_argument("--out", required=True, type=Path, help="the GIF to write (x.gif)")
    p.add_argument("--png", type=Path, default=None, help="the PNG of the path (default: --out with .png)")
    p.add_argument("--seed", type=int, default=0, help="seed of the road and of the policy's randomness")
    p.add_argument("--scenario", choices=SCENARIO_NAMES, default=None, help="a fixed initial situation")
    p.add_argument("--steps", type=int, default=None, help="cut the episode after this many steps")
    p.add_argument("--fps", type=float, default=None, help="GIF frames per second (default: real time)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out: Path = args.out
    if out.suffix.lower() != ".gif":
        raise UserError(f"--out {out}: expected a file name ending in .gif")
    png: Path = args.png if args.png is not None else out.with_suffix(".png")
    if png.suffix.lower() != ".png":
        raise UserError(f"--png {png}: expected a file name ending in .png")
    if args.fps is not None and not 0 < args.fps <= 100:
        raise UserError(f"--fps {args.fps}: expected a number in (0, 100]")
    result = render_episode(
        args.policy,
        gif_path=out,
        png_path=png,
        seed=args.seed,
        scenario=args.scenario,
        steps=args.steps,
        fps=args.fps,
    )
    ending = "a collision" if result.collision else "no collision"
    print(f"episode: {result.length} steps, {ending}")
    print(f"wrote {result.gif} ({result.length + 1} frames)")
    print(f"wrote {result.png}")
    return 0
