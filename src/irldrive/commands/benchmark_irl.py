"""`irldrive benchmark-irl`: IRL methods and behaviour cloning against a known reward (see
`irldrive.groundtruth.benchmark` for the protocol and the files); prints and writes the table and a
figure of score against the number of demonstrations."""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from irldrive.commands.benchmark_common import (
    add_grid_arguments,
    add_reward_argument,
    grid_progress,
    markdown_grid,
    num,
    pct,
    score_text,
)
from irldrive.errors import UserError
from irldrive.groundtruth.benchmark import (
    BC,
    METHODS,
    TRAFFIC,
    TRUE_REWARD,
    Benchmark,
    RunKey,
    aggregate,
    plan,
    run_one,
    train_expert,
)
from irldrive.groundtruth.catalog import resolve_reward
from irldrive.groundtruth.ray_grid import Task, import_ray, run_phases
from irldrive.groundtruth.settings import QUICK_DEMOS, QUICK_SEEDS, load_config
from irldrive.io import atomic_write_text
from irldrive.irl.methods import get_method, method_names
from irldrive.render.drawing import new_figure, save_figure

DEFAULT_DEMOS = "1,3,10,30,90"
DEFAULT_SEEDS = "5"
TABLE_FILE = "table.md"
RESULTS_FILE = "results.json"
FIGURE_FILE = "score_vs_demos.png"
METHOD_LABELS = {
    BC: "BC",
    **{name: get_method(name).label for name in method_names()},
    TRUE_REWARD: "DQN on r*",
}
"""Short names for tables (BC: behaviour cloning; DQN on r*: the true-reward reference)."""
LEGEND_LABELS = {**METHOD_LABELS, BC: "behaviour cloning", TRUE_REWARD: "DQN on r* (IRL's RL budget)"}


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "benchmark-irl",
        help="score IRL methods and behaviour cloning against an expert of a known reward",
        description=(
            "For each method x number of demonstrations x seed: learn from the demonstrations of an "
            "optimal expert for the reward, then score the policy on held-out scenarios of the normal "
            "and of a harder traffic (0 = random policy, 1 = expert). The method true_reward uses no "
            "demonstrations: the DQN trained on the reward itself for the IRL loop's RL budget. "
            "Resumable: finished runs in --out are skipped, the expert is cached."
        ),
    )
    add_reward_argument(p)
    p.add_argument(
        "--demos", default=None, help=f"numbers of demonstrations (default {DEFAULT_DEMOS}; --quick: 1,2)"
    )
    p.add_argument("--seeds", default=None, help=f"seeds per cell (default {DEFAULT_SEEDS}; --quick: 1)")
    add_grid_arguments(
        p, out=Path("runs") / "benchmark", json_help="print the table as JSON (one row per method and demos)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # Every input is checked before any training starts.
    methods = parse_methods(args.methods)
    demos = parse_demos(args.demos or (",".join(map(str, QUICK_DEMOS)) if args.quick else DEFAULT_DEMOS))
    seeds = parse_seeds(args.seeds or (str(QUICK_SEEDS) if args.quick else DEFAULT_SEEDS))
    config, bench = load_config(args.config, args.set, quick=args.quick)
    name, reward = resolve_reward(args.reward, config.sim)
    if args.ray:
        import_ray()  # a one-line error now, not after the expert
    bm = Benchmark(
        reward_name=name,
        reward=reward,
        config=config,
        bench=bench,
        out=args.out,
        expert_cache=args.expert_cache,
    )
    bm.start()
    err = Console(stderr=True)
    show = not args.no_progress
    keys = plan(methods, demos, seeds)
    if args.ray:
        results = on_ray(bm, keys, max(demos), args.ray_address, console=err, show=show)
    else:
        results = in_this_process(bm, keys, max(demos), console=err, show=show, json_out=args.json)
    rows = aggregate(results, methods, demos)
    refs = bm.reference_summary()
    command = _command_line(args, methods, demos, seeds)
    payload = {
        "reward": name,
        "command": command,
        "methods": list(methods),
        "demos": list(demos),
        "seeds": seeds,
        "reference": refs,
        "rows": rows,
        "runs": results,
        "settings": bm.settings(),
    }
    atomic_write_text(args.out / RESULTS_FILE, json.dumps(payload, indent=1) + "\n")
    atomic_write_text(
        args.out / TABLE_FILE, markdown_table(rows, refs, reward=name, seeds=seeds, command=command)
    )
    figure(rows, results, methods, args.out / FIGURE_FILE, reward=name, seeds=seeds)
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        console = Console()
        console.print(rich_table(rows, refs, reward=name, seeds=seeds))
        console.print(f"wrote {args.out / TABLE_FILE}, {RESULTS_FILE} and {FIGURE_FILE}", highlight=False)
    return 0


def in_this_process(
    bm: Benchmark, keys: list[RunKey], max_demos: int, *, console: Console, show: bool, json_out: bool
) -> list[dict[str, Any]]:
    """The expert, then every run, one after the other, with a progress bar."""
    bm.expert(progress=show and not json_out, say=lambda m: console.print(m, highlight=False))
    results = []
    progress = grid_progress("benchmark", "runs", console=console, show=show)
    with progress:
        task = progress.add_task("", total=len(keys))
        for key in keys:
            progress.update(task, description=key.name)

            def say(message: str, label: str = key.name) -> None:
                progress.update(task, description=f"{label}: {message[:60]}")

            results.append(bm.run(key, max_demos=max_demos, say=say))
            progress.advance(task)
    return results


def on_ray(
    bm: Benchmark, keys: list[RunKey], max_demos: int, address: str | None, *, console: Console, show: bool
) -> list[dict[str, Any]]:
    """The expert, then every run, as Ray tasks (`irldrive.groundtruth.ray_grid`)."""
    phases = [
        ("expert", [Task("expert", train_expert, (bm.spec,))]),
        ("runs", [Task(key.name, run_one, (bm.spec, key, max_demos)) for key in keys]),
    ]
    return list(run_phases(phases, address=address, log=bm.log, console=console, show=show)[1])


def parse_methods(text: str) -> tuple[str, ...]:
    """'bc,mwal' -> ('bc', 'mwal') in the order of METHODS; UserError for an unknown or no method."""
    names = [m.strip() for m in text.split(",") if m.strip()]
    unknown = [m for m in names if m not in METHODS]
    if unknown or not names:
        raise UserError(
            f"--methods {text!r}: expected a comma-separated list of {', '.join(METHODS)}"
            + (f" (unknown: {unknown[0]!r})" if unknown else "")
        )
    return tuple(m for m in METHODS if m in names)


def parse_demos(text: str) -> tuple[int, ...]:
    """'1,3,10' -> (1, 3, 10), sorted and without repeats; UserError unless all are positive integers."""
    parts = [p.strip() for p in text.split(",")]
    bad = [p for p in parts if not (p.isdigit() and int(p) >= 1)]
    if bad:
        raise UserError(
            f"--demos {text!r}: expected a comma-separated list of positive integers, got {bad[0]!r}"
        )
    return tuple(sorted({int(p) for p in parts}))


def parse_seeds(text: str) -> int:
    """'5' -> 5; UserError unless a positive integer."""
    if not (text.strip().isdigit() and int(text) >= 1):
        raise UserError(f"--seeds {text!r}: expected a positive integer")
    return int(text)


def _command_line(args: argparse.Namespace, methods: Sequence[str], demos: Sequence[int], seeds: int) -> str:
    parts = ["irldrive benchmark-irl", f"--reward {args.reward}", f"--demos {','.join(map(str, demos))}"]
    parts.append(f"--seeds {seeds}")
    if tuple(methods) != METHODS:
        parts.append(f"--methods {','.join(methods)}")
    if args.config is not None:
        parts.append(f"--config {args.config}")
    parts += [f"--set {s}" for s in args.set]
    if args.quick:
        parts.append("--quick")
    return " ".join(parts)


COLUMNS = (
    "method",
    "demos",
    "score ± 95% CI",
    "collisions",
    "gap",
    "harder: score ± 95% CI",
    "collisions",
    "gap",
    "EPIC",
    "seconds",
)
"""Table columns; "gap" is the feature gap ||mu_E - mu_A||, the second group the harder traffic's;
EPIC the distance of the learned reward from r* (`irldrive.eval.epic`)."""


def _cells(row: dict[str, Any]) -> list[str]:
    return [
        METHOD_LABELS[row["method"]],
        "-" if row["method"] == TRUE_REWARD else str(row["demos"]),
        score_text(row, ""),
        pct(row["collision_rate"]),
        num(row["feature_gap"]),
        score_text(row, "harder_"),
        pct(row["harder_collision_rate"]),
        num(row["harder_feature_gap"]),
        num(row.get("epic")),
        num(row["seconds"], 1),
    ]


def _reference_lines(refs: dict[str, dict[str, float]]) -> list[str]:
    lines = []
    for traffic in TRAFFIC:
        r = refs[traffic]
        lines.append(
            f"{traffic} traffic: expert return {r['expert_return']:.2f} (collisions "
            f"{pct(r['expert_collision_rate'])}), random policy {r['random_return']:.2f} "
            f"({pct(r['random_collision_rate'])})"
            + (f"; r*'s best linear fit: EPIC {r['linear_fit_epic']:.3f}" if "linear_fit_epic" in r else "")
        )
    return lines


def rich_table(
    rows: list[dict[str, Any]], refs: dict[str, dict[str, float]], *, reward: str, seeds: int
) -> Table:
    """The table for the terminal."""
    table = Table(
        title=f"benchmark-irl: reward {reward}, {seeds} seed{'s' if seeds > 1 else ''} per row",
        caption="\n".join(_reference_lines(refs)),
    )
    for col in COLUMNS:
        table.add_column(col, justify="left" if col == "method" else "right")
    for row in rows:
        table.add_row(*_cells(row))
    return table


def markdown_table(
    rows: list[dict[str, Any]], refs: dict[str, dict[str, float]], *, reward: str, seeds: int, command: str
) -> str:
    """table.md: the command, the table, and the reference returns."""
    lines = [
        f"Reward `{reward}`, {seeds} seed(s) per row. Score: 0 = random policy, 1 = expert, with its 95% "
        "interval over seeds; collisions and gap (the feature gap ||mu_E - mu_A||) are means over seeds, "
        "first on held-out scenarios of the demonstrations' traffic, then of the harder traffic; seconds: "
        "wall time of learning. BC = behaviour cloning. DQN on r* = no demonstrations: the IRL step's DQN "
        "trained on the true reward for the IRL loop's whole RL budget, what IRL reaches if it finds r*. "
        "EPIC: the EPIC distance (0 = the same reward up to scale and a constant, 1 = its negation) of "
        "the reward an IRL method's final policy was trained on from r*, over the pooled states of the "
        "expert's, the random policy's and that run's policy's held-out episodes (demonstrations' "
        "traffic), mean over seeds; - where there is no one learned reward (BC, MWAL's mixture).",
        "",
        f"`{command}`",
        "",
        *markdown_grid(COLUMNS, [_cells(row) for row in rows]),
    ]
    lines.append("")
    lines += [f"- {line}" for line in _reference_lines(refs)]
    return "\n".join(lines) + "\n"


def figure(
    rows: list[dict[str, Any]],
    runs: list[dict[str, Any]],
    methods: Sequence[str],
    path: Path,
    *,
    reward: str,
    seeds: int,
) -> Path:
    """Score against the number of demonstrations, one panel per traffic setting: per method the mean
    over seeds (line), each seed's score (dots, nudged sideways per method) and, from three seeds on,
    the 95% interval over seeds (band; at two seeds Student's t spans 12.7 standard errors and would
    hide the rest: the table gives it). The y-axis spans the scores themselves."""
    fig, axes = new_figure(ncols=2, figsize=(9.0, 3.4))
    demos = sorted({r["demos"] for r in rows if r["method"] != TRUE_REWARD})
    log_x = len(demos) > 1 and demos[-1] / demos[0] >= 10
    colours = {method: f"C{j % 10}" for j, method in enumerate(METHODS)}  # matplotlib's colour cycle
    for ax, traffic in zip(axes, TRAFFIC, strict=True):
        prefix = "" if traffic == "normal" else f"{traffic}_"
        points = [r[traffic]["score"] for r in runs if r[traffic]["score"] is not None]
        for j, method in enumerate(methods):
            k = 0.03 * (j - (len(methods) - 1) / 2)  # sideways nudge of this method's dots
            mine = [r for r in rows if r["method"] == method and r[f"{prefix}score"] is not None]
            if not mine:
                continue
            colour = colours[method]
            if method == TRUE_REWARD:  # no demonstrations: a level across the panel
                ax.axhline(
                    mine[0][f"{prefix}score"], color=colour, linestyle="-.", label=LEGEND_LABELS[method]
                )
                continue
            x = [r["demos"] for r in mine]
            ax.plot(
                x, [r[f"{prefix}score"] for r in mine], marker="o", color=colour, label=LEGEND_LABELS[method]
            )
            banded = [r for r in mine if r[f"{prefix}score_ci95"] is not None and r["seeds"] >= 3]
            if banded:
                lo, hi = zip(*(r[f"{prefix}score_ci95"] for r in banded), strict=True)
                ax.fill_between([r["demos"] for r in banded], lo, hi, color=colour, alpha=0.12, linewidth=0)
            dots = [
                (r["demos"] * (1 + k) if log_x else r["demos"] + k, r[traffic]["score"])
                for r in runs
                if r["method"] == method and r[traffic]["score"] is not None
            ]
            ax.scatter(*zip(*dots, strict=True), color=colour, s=9, alpha=0.6)
        ax.axhline(1.0, color="0.4", linestyle="--", linewidth=0.8)
        ax.axhline(0.0, color="0.4", linestyle=":", linewidth=0.8)
        ax.set_ylim(min(-0.1, *points) - 0.05, max(1.1, *points) + 0.05)
        if log_x:
            ax.set_xscale("log")
        ax.set_xticks(demos, [str(d) for d in demos])
        ax.set_xlabel("demonstrations")
        ax.set_title(f"{traffic} traffic")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("score (1 = expert, 0 = random)")
    axes[0].legend(fontsize=8)
    band = "line: mean, dots: seeds" + (", band: 95% interval" if seeds >= 3 else "")
    fig.suptitle(f"reward {reward}, {seeds} seed{'s' if seeds > 1 else ''} ({band})", fontsize=10)
    return save_figure(fig, path, dpi=100)
