"""`irldrive benchmark-transfer`: rewards learned in `paper`, policies retrained on them in changed
worlds (see `irldrive.groundtruth.transfer` for the protocol and the files); prints and writes the
table (method x world), a figure of the scores and a figure of the paths."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from irldrive.commands.benchmark_common import (
    add_grid_arguments,
    add_reward_argument,
    grid_progress,
    markdown_grid,
    pct,
    score_text,
)
from irldrive.commands.benchmark_irl import METHOD_LABELS, parse_methods, parse_seeds
from irldrive.errors import UserError
from irldrive.groundtruth.benchmark import BC, METHODS, TRUE_REWARD
from irldrive.groundtruth.catalog import resolve_reward
from irldrive.groundtruth.ray_grid import Task, import_ray, run_phases
from irldrive.groundtruth.settings import load_config
from irldrive.groundtruth.transfer import (
    AS_LEARNED,
    EPISODE_FILE,
    LOOP,
    RETRAINED,
    Cell,
    Transfer,
    aggregate,
    learn_one,
    load_episode,
    plan,
    run_cell,
    train_world_expert,
)
from irldrive.io import atomic_write_text
from irldrive.render.drawing import draw_cars, draw_paths, draw_road, new_figure, path_x_range, save_figure
from irldrive.sim.worlds import World, resolve_worlds, world_names

DEFAULT_WORLDS = "fast,gentle_steering,dense,narrow"
DEFAULT_DEMOS = 90
DEFAULT_SEEDS = 3
QUICK_WORLDS = "fast,narrow"
QUICK_DEMOS = 2
QUICK_SEEDS = 1
# Named apart from benchmark-irl's files: an --out may hold both benchmarks (the transfer benchmark then
# reuses benchmark-irl's learning runs of the same settings).
TABLE_FILE = "transfer_table.md"
RESULTS_FILE = "transfer_results.json"
SCORES_FIGURE = "transfer_scores.png"
PATHS_FIGURE = "transfer_paths.png"


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "benchmark-transfer",
        help="learn a reward where the demonstrations were driven, retrain on it in changed worlds",
        description=(
            "Each method learns from an optimal expert's demonstrations in the paper's world; then, in "
            "each test world, behaviour cloning's policy drives as it is, each IRL method's learned "
            "reward trains a fresh DQN there (and the IRL loop's own policy drives unretrained), and "
            "everything is scored against an expert retrained on the reward in that world (1) and "
            "the random policy (0). Resumable: finished cells in --out are skipped, experts are cached "
            "by reward and world."
        ),
    )
    add_reward_argument(p)
    p.add_argument(
        "--worlds",
        default=None,
        help=(
            f"test worlds: shipped ({', '.join(world_names())}) or name:sim.field=value,... "
            f"(default {DEFAULT_WORLDS}; --quick: {QUICK_WORLDS})"
        ),
    )
    p.add_argument(
        "--demos",
        default=None,
        help=f"number of demonstrations (default {DEFAULT_DEMOS}; --quick: {QUICK_DEMOS})",
    )
    p.add_argument("--seeds", default=None, help=f"seeds (default {DEFAULT_SEEDS}; --quick: {QUICK_SEEDS})")
    add_grid_arguments(
        p,
        out=Path("runs") / "transfer",
        json_help="print the rows as JSON (one per method, policy and world)",
    )
    p.set_defaults(func=run)


def parse_demos(text: str) -> int:
    """'90' -> 90; UserError unless a positive integer."""
    if not (text.strip().isdigit() and int(text) >= 1):
        raise UserError(f"--demos {text!r}: expected one positive integer (the number of demonstrations)")
    return int(text)


def run(args: argparse.Namespace) -> int:
    # Every input is checked before any training starts.
    methods = parse_methods(args.methods)
    demos = parse_demos(args.demos or str(QUICK_DEMOS if args.quick else DEFAULT_DEMOS))
    seeds = parse_seeds(args.seeds or str(QUICK_SEEDS if args.quick else DEFAULT_SEEDS))
    config, bench = load_config(args.config, args.set, quick=args.quick)
    worlds = resolve_worlds(args.worlds or (QUICK_WORLDS if args.quick else DEFAULT_WORLDS), config.sim)
    name, reward = resolve_reward(args.reward, config.sim)
    tb = Transfer(
        reward_name=name,
        reward=reward,
        config=config,
        bench=bench,
        worlds=worlds,
        demos=demos,
        out=args.out,
        expert_cache=args.expert_cache,
    )
    if args.ray:
        import_ray()  # a one-line error now, not after the experts
    tb.start()
    err = Console(stderr=True)
    show = not args.no_progress
    cells = plan(methods, worlds, seeds, config)
    if args.ray:
        results = on_ray(tb, cells, args.ray_address, console=err, show=show)
    else:
        results = in_this_process(tb, cells, console=err, show=show, json_out=args.json)

    world_list = [w.name for w in worlds]
    rows = aggregate(results, methods, world_list)
    refs = tb.reference_summary()
    command = _command_line(args, methods, worlds, demos, seeds)
    payload = {
        "reward": name,
        "command": command,
        "methods": list(methods),
        "worlds": world_list,
        "demos": demos,
        "seeds": seeds,
        "reference": refs,
        "rows": rows,
        "cells": results,
        "settings": tb.settings(),
    }
    atomic_write_text(args.out / RESULTS_FILE, json.dumps(payload, indent=1) + "\n")
    atomic_write_text(
        args.out / TABLE_FILE, markdown_table(rows, refs, reward=name, seeds=seeds, command=command)
    )
    scores_figure(rows, results, world_list, args.out / SCORES_FIGURE, reward=name, seeds=seeds)
    paths_figure(tb, methods, worlds, args.out / PATHS_FIGURE, reward=name)
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        console = Console()
        console.print(rich_table(rows, refs, reward=name, seeds=seeds))
        console.print(
            f"wrote {args.out / TABLE_FILE}, {RESULTS_FILE}, {SCORES_FIGURE} and {PATHS_FIGURE}",
            highlight=False,
        )
    return 0


def in_this_process(
    tb: Transfer, cells: list[Cell], *, console: Console, show: bool, json_out: bool
) -> list[dict[str, Any]]:
    """The experts (each a long training with its own bar: `paper`'s, whose demonstrations every
    method learns from, then each test world's), then every cell, one after the other."""
    say = lambda m: console.print(m, highlight=False)  # noqa: E731
    tb.source.expert(progress=show and not json_out, say=say)
    for world in tb.worlds:
        tb.expert(world, progress=show and not json_out, say=say)
    results = []
    progress = grid_progress("transfer", "cells", console=console, show=show)
    with progress:
        task = progress.add_task("", total=len(cells))
        for cell in cells:
            label = f"{cell.world}/{cell.name}"
            progress.update(task, description=label)

            def say_cell(message: str, label: str = label) -> None:
                progress.update(task, description=f"{label}: {message[:60]}")

            results.append(tb.run(cell, say=say_cell))
            progress.advance(task)
    return results


def on_ray(
    tb: Transfer, cells: list[Cell], address: str | None, *, console: Console, show: bool
) -> list[dict[str, Any]]:
    """The experts, then each IRL method's learning per seed that an unfinished cell needs, then
    every cell, as Ray tasks (`irldrive.groundtruth.ray_grid`)."""
    experts = [Task("expert-paper", train_world_expert, (tb.spec, None))]
    experts += [Task(f"expert-{w}", train_world_expert, (tb.spec, w)) for w in tb.worlds]
    learning = sorted(
        {
            (c.method, c.seed)
            for c in cells
            if c.method not in (BC, TRUE_REWARD) and tb.load_result(c) is None
        },
        key=lambda ms: (ms[1], METHODS.index(ms[0])),
    )
    phases = [
        ("experts", experts),
        ("learning", [Task(f"{m}-d{tb.demos}-s{s}", learn_one, (tb.spec, m, s)) for m, s in learning]),
        ("cells", [Task(f"{c.world}-{c.name}", run_cell, (tb.spec, c)) for c in cells]),
    ]
    return list(run_phases(phases, address=address, log=tb.log, console=console, show=show)[2])


def _command_line(
    args: argparse.Namespace, methods: tuple[str, ...], worlds: tuple[World, ...], demos: int, seeds: int
) -> str:
    specs = ",".join(w.name if w.name in world_names() else w.spec for w in worlds)
    parts = [
        "irldrive benchmark-transfer",
        f"--reward {args.reward}",
        f"--demos {demos}",
        f"--seeds {seeds}",
        f"--worlds {specs}",
    ]
    if methods != METHODS:
        parts.append(f"--methods {','.join(methods)}")
    if args.config is not None:
        parts.append(f"--config {args.config}")
    parts += [f"--set {s}" for s in args.set]
    if args.quick:
        parts.append("--quick")
    return " ".join(parts)


def row_label(method: str, policy: str) -> str:
    """'projection, retrained' style labels: which method, and which of its policies."""
    if method == BC:
        return "BC"
    if method == TRUE_REWARD:
        return "DQN on r*"
    return f"{METHOD_LABELS[method]}, {'retrained' if policy == RETRAINED else 'loop policy'}"


def _row_keys(rows: list[dict[str, Any]]) -> list[tuple[str, str]]:
    """The (method, policy) pairs of the rows, in the rows' order, each once."""
    keys: list[tuple[str, str]] = []
    for r in rows:
        if (r["method"], r["policy"]) not in keys:
            keys.append((r["method"], r["policy"]))
    return keys


def _worlds_of(rows: list[dict[str, Any]]) -> list[str]:
    out: list[str] = []
    for r in rows:
        if r["world"] not in out:
            out.append(r["world"])
    return out


def _grid(rows: list[dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """The method x world table: a header and one line per (method, policy); each world's cell is
    "score ± CI (collisions), EPIC"."""
    worlds = _worlds_of(rows)
    header = ["policy", *worlds]
    lines = []
    for method, policy in _row_keys(rows):
        cells = [row_label(method, policy)]
        for world in worlds:
            r = next(
                (r for r in rows if (r["method"], r["policy"], r["world"]) == (method, policy, world)), None
            )
            if r is None:
                cells.append("-")
                continue
            text = f"{score_text(r)} ({pct(r['collision_rate'])})"
            if r["epic"] is not None:
                text += f", EPIC {r['epic']:.2f}"
            cells.append(text)
        lines.append(cells)
    return header, lines


def _reference_lines(refs: dict[str, dict[str, Any]]) -> list[str]:
    lines = []
    for r in refs.values():
        trained = "" if r["expert_seconds"] is None else f", trained in {r['expert_seconds'] / 60:.1f} min"
        lines.append(
            f"{r['world']}: expert return {r['expert_return']:.2f} (collisions {pct(r['expert_collision_rate'])}"
            f"{trained}), random policy {r['random_return']:.2f} ({pct(r['random_collision_rate'])})"
        )
    return lines


def rich_table(
    rows: list[dict[str, Any]], refs: dict[str, dict[str, Any]], *, reward: str, seeds: int
) -> Table:
    """The table for the terminal."""
    header, lines = _grid(rows)
    table = Table(
        title=f"benchmark-transfer: reward {reward}, {seeds} seed{'s' if seeds > 1 else ''} per cell "
        "(score ± 95% CI (collisions), EPIC)",
        caption="\n".join(_reference_lines(refs)),
    )
    for col in header:
        table.add_column(col, justify="left" if col == "policy" else "right")
    for line in lines:
        table.add_row(*line)
    return table


def markdown_table(
    rows: list[dict[str, Any]], refs: dict[str, dict[str, Any]], *, reward: str, seeds: int, command: str
) -> str:
    """table.md: the command, the method x world table, and the references."""
    header, lines = _grid(rows)
    text = [
        f"Reward `{reward}`, {seeds} seed(s) per cell. Every method learned from the same demonstrations "
        "in `paper`; each cell is the score in that world (0 = random policy, 1 = the expert retrained "
        "on r* there) ± its 95% interval over seeds, the collision rate, and the EPIC distance of the "
        "learned reward from r* over the world's expert's, random policy's and the policy's own "
        "held-out states. BC drives as it learned; 'retrained' is a fresh DQN trained in the world on "
        "the method's learned reward; 'loop policy' is the IRL loop's own policy from `paper`, "
        "unretrained; DQN on r* is the same retraining on the true reward (the RL step's ceiling).",
        "",
        f"`{command}`",
        "",
        *markdown_grid(header, lines),
    ]
    text.append("")
    text += [f"- {line}" for line in _reference_lines(refs)]
    return "\n".join(text) + "\n"


def scores_figure(
    rows: list[dict[str, Any]],
    cells: list[dict[str, Any]],
    worlds: list[str],
    path: Path,
    *,
    reward: str,
    seeds: int,
) -> Path:
    """Score per world: one marker per (method, policy) with its 95% interval over seeds (from two
    seeds on) and each seed's score as a dot, side by side within the world's slot."""
    keys = _row_keys(rows)
    fig, axes = new_figure(figsize=(max(6.0, 1.9 * len(worlds) + 2.5), 3.8))
    ax = axes[0]
    width = 0.8 / max(len(keys), 1)
    for j, (method, policy) in enumerate(keys):
        colour = f"C{j % 10}"
        offset = (j - (len(keys) - 1) / 2) * width
        mine = [r for r in rows if (r["method"], r["policy"]) == (method, policy)]
        xs = [worlds.index(r["world"]) + offset for r in mine]
        ys = [r["score"] for r in mine]
        lo = [r["score"] - r["score_ci95"][0] if r["score_ci95"] else 0.0 for r in mine]
        hi = [r["score_ci95"][1] - r["score"] if r["score_ci95"] else 0.0 for r in mine]
        marker = "s" if policy == LOOP else "o"
        ax.errorbar(
            xs, ys, yerr=[lo, hi], fmt=marker, color=colour, capsize=2, label=row_label(method, policy)
        )
        dots = [
            (worlds.index(c["world"]) + offset, c["score"])
            for c in cells
            if (c["method"], c["policy"]) == (method, policy) and c["score"] is not None
        ]
        if dots:
            ax.scatter(*zip(*dots, strict=True), color=colour, s=8, alpha=0.5)
    ax.axhline(1.0, color="0.4", linestyle="--", linewidth=0.8)
    ax.axhline(0.0, color="0.4", linestyle=":", linewidth=0.8)
    ax.set_xticks(range(len(worlds)), worlds)
    ax.set_ylabel("score (1 = expert retrained there, 0 = random)")
    ax.grid(alpha=0.3, axis="y")
    fig.legend(fontsize=7, loc="outside right upper")
    ax.set_title(f"reward {reward}: learned in paper, scored in each world ({seeds} seed{'s' if seeds > 1 else ''})",
                 fontsize=10)  # fmt: skip
    return save_figure(fig, path, dpi=100)


def paths_figure(
    tb: Transfer, methods: tuple[str, ...], worlds: tuple[World, ...], path: Path, *, reward: str
) -> Path:
    """One road per world: the first held-out episode of seed 0 as driven by the expert retrained there
    (black), behaviour cloning and each IRL method's retrained DQN, with the other cars at the start;
    a cross where a path ended in a collision."""
    fig, axes = new_figure(nrows=len(worlds), figsize=(11.0, 2.2 * len(worlds) + 0.6))
    for ax, world in zip(np.atleast_1d(axes), worlds, strict=True):
        ref = tb.reference(world.name)
        batch = ref.expert.first_batch
        n = int(np.asarray(batch.length)[0]) + 1
        paths = [np.asarray(batch.ego)[0, :n, :2]]
        labels = ["expert (retrained here)"]
        crashes = [bool(np.asarray(batch.collision)[0])]
        for method in methods:
            policy = RETRAINED if method != BC else AS_LEARNED
            file = tb.cell_dir(Cell(method, policy, world.name, 0)) / EPISODE_FILE
            if method == TRUE_REWARD or not file.exists():
                continue
            episode = load_episode(file)
            paths.append(episode["ego"][:, :2])
            labels.append(row_label(method, policy))
            crashes.append(bool(episode["collision"]))
        active = np.asarray(batch.car_active)[0, 0]
        cars = np.asarray(batch.cars)[0, 0, active, :2]
        x_range = path_x_range([*paths, cars.reshape(-1, 2)], margin=world.params.car_length)
        draw_road(ax, world.params, x_range)
        draw_cars(ax, cars, world.params, label="other cars at the start")
        colours = ["#111111", "#e61414", "#ff9f1c", "#2ec4b6", "#9b5de5", "#3a86ff", "#f15bb5"]
        draw_paths(ax, paths, labels, colours=colours[: len(paths)], legend=False)
        for p, crashed, colour in zip(paths, crashes, colours, strict=False):
            if crashed:
                ax.plot([p[-1, 0]], [p[-1, 1]], "X", color=colour, markersize=9, zorder=4)
        ax.set_title(world.describe(), fontsize="small")
        ax.legend(fontsize=6, loc="upper left", ncol=3, framealpha=0.85)
    fig.suptitle(f"reward {reward}: seed 0's first held-out road in each world (X: a collision)", fontsize=10)
    return save_figure(fig, path, dpi=100)
