"""`irldrive demos`: generate, look at and check expert demonstration sets.

    irldrive demos [--expert scripted] [--episodes 90] [--seed 0] [--out demos/paper.npz]
                   [--style.home_lane 0 ...] [--config FILE] [--set sim.field=value ...]
    irldrive demos generate ...              the same as the form above
    irldrive demos show demos/paper.npz [--png PATH]
    irldrive demos check [--episodes 1000] [--seed 0] [--style.FIELD V ...]

The plain form generates (`irldrive demos --expert scripted --episodes 90 ...` works),
`show` prints a summary of a file and draws its paths to a PNG, and `check` rolls the expert out
without writing anything and exits 1 unless it never collided and kept to the lane centres.
With --config the simulator and the demos' defaults (episodes, seed, style) come from an experiment
config's [sim] and [demos] sections; the flags override them.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from irldrive.config import from_dict, to_dict
from irldrive.data.summary import TrajectorySummary, summarise
from irldrive.data.trajectories import Trajectories
from irldrive.errors import UserError
from irldrive.experts.scripted import ScriptedStyle, check_style
from irldrive.sim.params import SimParams

EXPERTS = ("scripted",)
DEFAULT_OUT = Path("demos/paper.npz")
KEEPING_LIMIT = 0.3
"""`demos check` fails if the mean |offset| from the lane centre outside lane changes exceeds this (m)."""


def _style_fields() -> list[tuple[str, type]]:
    hints = typing.get_type_hints(ScriptedStyle)
    return [(f.name, hints[f.name]) for f in dataclasses.fields(ScriptedStyle)]


def _add_generate_arguments(p: argparse.ArgumentParser, *, episodes_default: str) -> None:
    p.add_argument("--expert", choices=EXPERTS, default="scripted", help="which expert drives")
    p.add_argument(
        "--episodes", type=int, default=None, help=f"episodes to roll out (default {episodes_default})"
    )
    p.add_argument(
        "--seed", type=int, default=None, help="seed of the roads and traffic (default: the config's, 0)"
    )
    p.add_argument("--chunk", type=int, default=64, help="roads rolled out together (default 64)")
    p.add_argument("--config", type=Path, default=None, help="experiment config: its [sim] and [demos]")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.FIELD=VALUE",
        help="override a config field, e.g. --set sim.max_cars=1 (repeatable)",
    )
    style = p.add_argument_group("the scripted expert's style (see irldrive.experts.scripted.ScriptedStyle)")
    defaults = ScriptedStyle()
    for name, tp in _style_fields():
        style.add_argument(
            f"--style.{name}",
            dest=f"style.{name}",
            type=tp,
            default=None,
            metavar=tp.__name__.upper(),
            help=f"default {getattr(defaults, name)}",
        )


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demos",
        help="generate, show or check expert demonstrations",
        description=__doc__.split("\n\n", 2)[2] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_generate_arguments(p, episodes_default="the config's, 90")
    p.add_argument("--out", type=Path, default=None, help=f"file to write (default {DEFAULT_OUT})")
    p.add_argument("--force", action="store_true", help="overwrite a file of recorded (person) episodes")
    p.set_defaults(func=run_generate, episodes_default=None)
    sub = p.add_subparsers(dest="demos_command", metavar="{generate,show,check}")

    g = sub.add_parser("generate", help="roll out the expert and write the demonstrations (the default)")
    _add_generate_arguments(g, episodes_default="the config's, 90")
    g.add_argument("--out", type=Path, default=None, help=f"file to write (default {DEFAULT_OUT})")
    g.add_argument("--force", action="store_true", help="overwrite a file of recorded (person) episodes")
    g.set_defaults(func=run_generate, episodes_default=None)

    s = sub.add_parser("show", help="summarise a demonstrations file and draw its paths to a PNG")
    s.add_argument("file", type=Path, help="a demonstrations file (.npz)")
    s.add_argument("--png", type=Path, default=None, help="picture to write (default: FILE with .png)")
    s.set_defaults(func=run_show)

    c = sub.add_parser("check", help="roll the expert out, count collisions and check lane keeping")
    _add_generate_arguments(c, episodes_default="1000")
    c.set_defaults(func=run_check, episodes_default=1000)


def resolve(args: argparse.Namespace) -> tuple[SimParams, ScriptedStyle, int, int]:
    """(sim params, style, episodes, seed) from --config/--set, then the explicit flags."""
    if args.config is not None or args.set:
        from irldrive.experiment import load_experiment  # pulls in the DQN's config: only when asked

        config = load_experiment(args.config, args.set)
        params, base_style, config_episodes, config_seed = (
            config.sim,
            config.demos.expert,
            config.demos.episodes,
            config.demos.seed,
        )
    else:  # the experiment config's defaults
        params, base_style, config_episodes, config_seed = SimParams(), ScriptedStyle(), 90, 0
    style_data: dict[str, Any] = to_dict(base_style)
    for name, _ in _style_fields():
        value = getattr(args, f"style.{name}", None)
        if value is not None:
            style_data[name] = value
    style = from_dict(ScriptedStyle, style_data, where="--style")
    try:
        check_style(style, params)
    except ValueError as e:
        raise UserError(f"--style: {e}") from None
    episodes = args.episodes if args.episodes is not None else args.episodes_default or config_episodes
    seed = args.seed if args.seed is not None else config_seed
    if episodes < 1:
        raise UserError(f"--episodes must be >= 1, got {episodes}")
    if args.chunk < 1:
        raise UserError(f"--chunk must be >= 1, got {args.chunk}")
    return params, style, episodes, seed


def roll_out(args: argparse.Namespace, console: Console) -> Trajectories:
    """The expert's episodes for the resolved arguments, with a progress bar."""
    from irldrive.experts.generate import scripted_demonstrations

    params, style, episodes, seed = resolve(args)
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("episodes  {task.fields[rate]}"),
        TimeRemainingColumn(),
        console=console,
    )
    with progress:
        task = progress.add_task(f"{args.expert} expert, seed {seed}", total=episodes, rate="compiling")

        def advance(n: int) -> None:
            progress.advance(task, n)
            t = progress.tasks[task]
            rate = t.completed / t.elapsed if t.elapsed else 0.0
            progress.update(task, rate=f"{rate:.1f}/s")

        return scripted_demonstrations(
            style, params, episodes=episodes, seed=seed, chunk=args.chunk, on_chunk=advance
        )


def _refuse_overwriting_recordings(path: Path, force: bool) -> None:
    """Generated sets can be made again; recorded driving cannot: never overwrite it silently."""
    if force or not path.exists():
        return
    try:
        existing = Trajectories.load(path)
    except UserError:
        return  # not a readable set: nothing of value is lost
    if existing.source == "person":
        raise UserError(
            f"{path}: holds {existing.n_episodes} recorded (person) episodes; choose another --out "
            "or pass --force to overwrite them"
        )


def run_generate(args: argparse.Namespace) -> int:
    console = Console(stderr=True)
    out = args.out if args.out is not None else DEFAULT_OUT
    _refuse_overwriting_recordings(out, args.force)
    trajectories = roll_out(args, console)
    trajectories.save(out)
    summary = summarise(trajectories)
    print_summary(summary, title=f"{out}: {args.expert} expert", console=Console())
    Console().print(f"wrote {out} ({summary.episodes} episodes, {summary.collisions} collisions)")
    return 0


def run_check(args: argparse.Namespace) -> int:
    summary = summarise(roll_out(args, Console(stderr=True)))
    out = Console()
    print_summary(summary, title=f"{args.expert} expert check", console=out)
    ok = summary.collisions == 0 and summary.keeping_abs_offset < KEEPING_LIMIT
    verdict = "[green]PASS[/green]" if ok else "[red]FAIL[/red]"
    out.print(
        f"{verdict}: {summary.collisions} collisions in {summary.episodes} episodes; mean |offset| "
        f"outside lane changes {summary.keeping_abs_offset:.3f} m (limit {KEEPING_LIMIT} m)"
    )
    return 0 if ok else 1


def run_show(args: argparse.Namespace) -> int:
    trajectories = Trajectories.load(args.file)
    summary = summarise(trajectories)
    console = Console()
    print_summary(summary, title=f"{args.file}: {_describe_source(trajectories)}", console=console)
    png = args.png if args.png is not None else args.file.with_suffix(".png")
    if png.suffix.lower() != ".png":
        raise UserError(f"--png {png}: the picture's name must end in .png")
    draw_trajectories(trajectories, png)
    console.print(f"wrote {png}")
    return 0


def _describe_source(trajectories: Trajectories) -> str:
    src = trajectories.source
    if isinstance(src, str):
        return src
    name = str(src.get("expert", "policy"))
    return f"{name} expert, seed {trajectories.seed}"


def print_summary(summary: TrajectorySummary, *, title: str, console: Console) -> None:
    """The summary as a rich table."""
    table = Table(title=title, show_header=False, title_justify="left")
    table.add_column("what", style="bold")
    table.add_column("value", justify="right")
    table.add_row("episodes", f"{summary.episodes}")
    table.add_row("steps", f"{summary.steps} ({summary.mean_length:.1f} per episode)")
    collided = ", ".join(str(e) for e in summary.collision_episodes[:10])
    more = " ..." if len(summary.collision_episodes) > 10 else ""
    table.add_row(
        "collisions", f"{summary.collisions}" + (f" (episodes {collided}{more})" if collided else "")
    )
    for lane, f in enumerate(summary.lane_fractions):
        label = (
            " (rightmost)" if lane == 0 else " (leftmost)" if lane == len(summary.lane_fractions) - 1 else ""
        )
        table.add_row(f"time in lane {lane}{label}", f"{100 * f:.1f} %")
    per = summary.lane_changes / summary.episodes
    table.add_row("lane changes", f"{summary.lane_changes} ({per:.2f} per episode)")
    table.add_row("mean |lateral offset|", f"{summary.mean_abs_offset:.3f} m")
    table.add_row(
        f"  outside lane changes (±{summary.change_window} steps)",
        f"{summary.keeping_abs_offset:.3f} m over {100 * summary.keeping_fraction:.0f} % of states",
    )
    console.print(table)


def draw_trajectories(trajectories: Trajectories, png: Path) -> Path:
    """Every episode's path on the road (collisions marked), over a histogram of lateral positions."""
    from irldrive.render.drawing import (
        PATH_COLOURS,
        draw_paths,
        draw_road,
        new_figure,
        path_x_range,
        save_figure,
    )

    tr, params = trajectories, trajectories.params
    paths = [tr.ego[tr.episode(e), :2] for e in range(tr.n_episodes)]
    fig, axes = new_figure(nrows=2, figsize=(14.0, 6.0))
    road, hist = axes[0], axes[1]
    draw_road(road, params, path_x_range(paths, margin=params.car_length))
    alpha = max(0.08, min(0.8, 8.0 / tr.n_episodes))
    colour = PATH_COLOURS[0] + f"{round(alpha * 255):02x}"
    draw_paths(road, paths, [None] * len(paths), colours=[colour] * len(paths), linewidth=1.0, legend=False)
    ends = np.array([p[-1] for p, c in zip(paths, tr.episode_collision, strict=True) if c]).reshape(-1, 2)
    if len(ends):
        road.plot(ends[:, 0], ends[:, 1], "X", color="black", markersize=8, label="collision", zorder=4)
        road.legend(loc="upper right", fontsize="small", framealpha=0.85)
    road.set_title(f"{tr.n_episodes} episodes, {tr.n_steps} steps: {_describe_source(tr)}", fontsize="medium")
    width = params.road_width
    hist.hist(tr.ego[:, 1], bins=np.linspace(0.0, width, 121), color="#555555")
    for lane in range(params.n_lanes):
        hist.axvline(params.lane_centre(lane), color=PATH_COLOURS[0], linewidth=0.8, linestyle="--")
    hist.set_xlim(0.0, width)
    hist.set_yscale("log")
    hist.set_xlabel("y (m); dashed: lane centres")
    hist.set_ylabel("states")
    return save_figure(fig, png)
