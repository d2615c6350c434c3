"""The paper's figures as PNG: the learned weights per sensor and bin (its Figure 2), the agent's paths
in four fixed scenarios after chosen IRL iterations beside the expert's (its Figure 3), and the margin
t over the iterations; and the last seconds before an evaluation's collisions, with when the car
struck was in view."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.lines import Line2D

from irldrive.eval.collisions import StruckCarViews, sight_of, struck_car_views
from irldrive.render.drawing import (
    AGENT_COLOUR,
    CAR_COLOUR,
    car_track_segments,
    draw_cars,
    draw_paths,
    draw_road,
    new_figure,
    path_x_range,
    save_figure,
)
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import EpisodeBatch

"""Where `irldrive train` and `irldrive evaluate` put `collisions_figure`, relative to the run directory
(no file when the policy struck no car)."""

# One colour per sensor, as the paper's colour-code guide (tab10 order).
SENSOR_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")


def weights_figure(
    w: np.ndarray, params: SimParams, path: Path, *, sensors: Sequence[int] = range(7)
) -> Path:
    """Figure 2: the weight of each distance bin for the given sensors (a line each), the maximum of
    each sensor marked with a blue dot. x is the bin's lower edge in metres."""
    weights = np.asarray(w, np.float64).reshape(params.n_sensors, params.n_bins)
    edges = np.arange(params.n_bins) * params.bin_width
    fig, axes = new_figure(figsize=(8.0, 4.5))
    ax = axes[0]
    for i, k in enumerate(sensors):
        colour = SENSOR_COLOURS[i % len(SENSOR_COLOURS)]
        angle = params.sensor_angles_deg[k]
        side = "ahead" if angle == 0 else f"{abs(angle):g} deg {'right' if angle < 0 else 'left'}"
        ax.plot(edges, weights[k], marker=".", color=colour, label=f"sensor {k} ({side})")
        best = int(np.argmax(weights[k]))
        ax.plot([edges[best]], [weights[k, best]], "o", color="blue", markersize=7, zorder=5)
    ax.axhline(0.0, color="grey", linewidth=0.6)
    ax.set_xlabel("sensor reading: lower edge of the bin (m)")
    ax.set_ylabel("weight w")
    ax.set_title("Learned reward weights per distance bin (blue dots: each sensor's maximum)")
    ax.legend(fontsize="small", ncol=2)
    return save_figure(fig, path)


def margin_figure(ts: Sequence[float], path: Path, *, epsilon: float | None = None) -> Path:
    """t = ||mu_E - mu_bar|| after each IRL iteration (iteration 0: the random initial policy)."""
    fig, axes = new_figure(figsize=(6.0, 3.6))
    ax = axes[0]
    ax.plot(range(len(ts)), ts, marker="o", color="#d62728")
    if epsilon is not None:
        ax.axhline(epsilon, color="grey", linestyle="--", label=f"epsilon = {epsilon:g}")
        ax.legend()
    ax.set_xlabel("IRL iteration")
    ax.set_ylabel("t = ||mu_E - mu_bar||")
    ax.set_yscale("log")
    ax.set_title("Distance to the expert's feature expectations")
    return save_figure(fig, path)


def scenario_paths_figure(
    params: SimParams,
    scenario_names: Sequence[str],
    expert: Mapping[str, dict[str, np.ndarray]],
    agents: Mapping[int, Mapping[str, dict[str, np.ndarray]]],
    path: Path,
    *,
    descriptions: Mapping[str, str] | None = None,
) -> Path:
    """Figure 3: one column per scenario, one row per IRL iteration; each panel shows the agent's path
    (red) beside the expert's (black, dashed) and the other cars' tracks (blue).

    `expert[name]` and `agents[iteration][name]` hold the episode arrays of one road: "xy" (T, 2) path,
    "car_xy" (T, n, 2), "car_active" (T, n), "collision" () bool.
    """
    iterations = sorted(agents)
    fig, axes = new_figure(
        nrows=len(iterations),
        ncols=len(scenario_names),
        figsize=(4.2 * len(scenario_names), 1.9 * len(iterations)),
    )
    axes = np.asarray(axes).reshape(len(iterations), len(scenario_names))
    for r, it in enumerate(iterations):
        for c, name in enumerate(scenario_names):
            ax = axes[r, c]
            agent, exp = agents[it][name], expert[name]
            x_max = max(float(agent["xy"][:, 0].max()), float(exp["xy"][:, 0].max())) + params.car_length
            draw_road(ax, params, (-params.car_length, x_max))
            for seg in car_track_segments(agent["car_xy"], agent["car_active"]):
                ax.plot(seg[:, 0], seg[:, 1], color=CAR_COLOUR, linewidth=2.5, alpha=0.8, zorder=2)
            draw_paths(
                ax,
                [exp["xy"], agent["xy"]],
                ["expert", f"agent after IRL iteration {it}"],
                colours=["#111111", "#e61414"],
                linestyles=["--", "-"],
                legend=False,
            )
            if bool(agent["collision"]):
                ax.plot(*agent["xy"][-1], "X", color="black", markersize=9, zorder=5)
            title = (descriptions or {}).get(name, name)
            ax.set_title(
                f"({chr(97 + r * len(scenario_names) + c)}) {title}, iteration {it}", fontsize="small"
            )
            ax.set_xlabel("")
            ax.set_ylabel("")
    handles, _labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, ["expert", "agent"], loc="outside upper right", ncol=2, frameon=False)
    return save_figure(fig, path)


def collisions_figure(
    batch: EpisodeBatch,
    params: SimParams,
    path: Path,
    *,
    views: StruckCarViews | None = None,
    panels: int = 4,
    seconds: float = 10.0,
) -> Path | None:
    """The last `seconds` before the first `panels` collisions with a car of a batch, one road each:
    the agent's path (red), the car it struck (thick blue where some sensor saw it, dotted grey
    where no sensor did: `irldrive.eval.collisions`), the other car's track (thin), both cars'
    outlines at the impact. `views`: the batch's `struck_car_views`, if already computed. Returns None
    (and writes nothing) without a collision with a car."""
    views = struck_car_views(batch, params) if views is None else views
    sight = sight_of(views, params.dt)
    n = min(panels, views.episode.shape[0])
    if n == 0:
        return None
    ego, cars = np.asarray(batch.ego), np.asarray(batch.cars)
    active = np.asarray(batch.car_active, bool)
    fig, axes = new_figure(nrows=n, figsize=(11.0, 2.3 * n))
    window = round(seconds / params.dt)
    for r in range(n):
        ax = axes[r]
        e, slot, t1 = int(views.episode[r]), int(views.slot[r]), int(views.length[r])
        t0 = max(0, t1 - window)
        agent_xy = ego[e, t0 : t1 + 1, :2]
        struck_xy = cars[e, t0 : t1 + 1, slot, :2]
        seen = views.seen[r, t0 : t1 + 1]
        alive = np.arange(t0, t1 + 1) >= int(views.start[r])
        others = [k for k in range(cars.shape[2]) if k != slot]
        tracks = car_track_segments(cars[e, t0 : t1 + 1][:, others, :2], active[e, t0 : t1 + 1][:, others])
        draw_road(ax, params, path_x_range([agent_xy, struck_xy[alive], *tracks], margin=params.car_length))
        for seg in tracks:
            ax.plot(seg[:, 0], seg[:, 1], color=CAR_COLOUR, linewidth=1.0, alpha=0.6, zorder=2)
        # the struck car's track, one piece per run of steps in or out of view (each piece drawn to the
        # next step's point so that the runs join)
        for t in range(len(seen) - 1):
            if not alive[t]:
                continue
            piece = struck_xy[t : t + 2]
            if seen[t]:
                ax.plot(
                    piece[:, 0], piece[:, 1], color=CAR_COLOUR, linewidth=3.0, zorder=2, solid_capstyle="butt"
                )
            else:
                ax.plot(piece[:, 0], piece[:, 1], color="#b0b0b0", linewidth=2.0, linestyle=":", zorder=2)
        draw_cars(ax, struck_xy[-1:], params)
        draw_cars(ax, agent_xy[-1:], params, headings=ego[e, t1, 2:3], colour=AGENT_COLOUR)
        draw_paths(ax, [agent_xy], [None], legend=False)
        ax.plot(*agent_xy[-1], "X", color="black", markersize=9, zorder=5)
        out_of_view = float(np.sum(alive[:-1] & ~seen[:-1])) * params.dt  # the steps before the impact
        speed = "" if np.isnan(sight.speed[r]) else f" ({sight.speed[r]:.1f} m/s)"
        ax.set_title(
            f"episode {e}: the car struck{speed} was first seen {sight.first_seen[r]:.1f} s before the impact; "
            f"out of every sensor's view for {out_of_view:.1f} s of the last {(t1 - t0) * params.dt:.0f} s",
            fontsize="small",
        )
        ax.set_xlabel("")
    handles = [
        Line2D([], [], color=AGENT_COLOUR, linewidth=2.0, label="agent"),
        Line2D([], [], color=CAR_COLOUR, linewidth=3.0, label="car struck, in view of some sensor"),
        Line2D([], [], color="#b0b0b0", linewidth=2.0, linestyle=":", label="... out of every sensor's view"),
        Line2D([], [], color=CAR_COLOUR, linewidth=1.0, alpha=0.6, label="the other car"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=4, frameon=False, fontsize="small")
    return save_figure(fig, path)


def write_collisions_figure(
    batch: EpisodeBatch, params: SimParams, path: Path, *, views: StruckCarViews | None = None
) -> Path | None:
    """`collisions_figure` of a batch at `path`; without a collision with a car, removes a stale one."""
    written = collisions_figure(batch, params, path, views=views)
    if written is None:
        Path(path).unlink(missing_ok=True)
    return written
