"""What a training session reports once per chunk: a metrics record, `metrics.jsonl`, TensorBoard
event files (optional), and the learning-curve figure drawn from the records."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from irldrive.errors import UserError
from irldrive.io import atomic_write_text
from irldrive.rl.dqn import ChunkMetrics
from irldrive.runfiles import METRICS_FILE


def chunk_record(
    metrics: ChunkMetrics, *, env_steps: int, updates: int, chunk_env_steps: int, seconds: float, wall: float
) -> dict[str, Any]:
    """One JSON-ready line: counts are of the chunk; `env_steps` and `updates` are session totals,
    `seconds` the chunk's wall time (the first chunk's includes the compilation), `wall` the session's.

    episode_return / episode_length / collision_rate are means over the episodes that ended in the
    chunk (None if none did); loss and q_mean are means over its updates (None if none).
    """
    episodes = int(metrics.episodes)
    n_up = int(metrics.updates)
    return {
        "env_steps": env_steps,
        "updates": updates,
        "episodes": episodes,
        "episode_return": float(metrics.return_sum) / episodes if episodes else None,
        "episode_length": float(metrics.length_sum) / episodes if episodes else None,
        "collisions": int(metrics.collisions),
        "collision_rate": int(metrics.collisions) / episodes if episodes else None,
        "loss": float(metrics.loss_sum) / n_up if n_up else None,
        "q_mean": float(metrics.q_sum) / n_up if n_up else None,
        "epsilon": float(metrics.epsilon),
        "steps_per_second": chunk_env_steps / seconds if seconds > 0 else None,
        "wall_seconds": wall,
    }


class MetricsLog:
    """Appends records to out_dir/metrics.jsonl and, if asked, to TensorBoard event files."""

    def __init__(self, out_dir: Path | None, *, tensorboard: bool = False) -> None:
        self.path = None if out_dir is None else Path(out_dir) / METRICS_FILE
        self._tb = None
        if tensorboard:
            if out_dir is None:
                raise UserError("--tensorboard needs an output directory")
            try:
                from tensorboardX import SummaryWriter
            except ImportError:
                raise UserError(
                    "--tensorboard needs tensorboardX: pip install 'irldrive[tensorboard]'"
                ) from None
            self._tb = SummaryWriter(str(Path(out_dir) / "tensorboard"))

    def truncate(self, env_steps: int) -> None:
        """Drop records past `env_steps` (those a killed run wrote after its last checkpoint)."""
        if self.path is None or not self.path.exists():
            return
        kept = [r for r in read_metrics(self.path) if r["env_steps"] <= env_steps]
        atomic_write_text(self.path, "".join(json.dumps(r) + "\n" for r in kept))

    def write(self, record: dict[str, Any]) -> None:
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a") as fh:
                fh.write(json.dumps(record) + "\n")
        if self._tb is not None:
            for name, value in record.items():
                if name != "env_steps" and isinstance(value, int | float) and math.isfinite(value):
                    self._tb.add_scalar(f"dqn/{name}", value, record["env_steps"])
            self._tb.flush()

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def read_metrics(path: Path) -> list[dict[str, Any]]:
    """The records of a metrics.jsonl (a torn last line, from a kill mid-write, is skipped)."""
    out = []
    for line in Path(path).read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def plot_learning_curve(
    records: list[dict[str, Any]], path: Path, *, title: str = "DQN learning curve"
) -> None:
    """PNG of the mean episode return and the collision rate per chunk against env steps, with the
    greedy policy's validation return and collision rate of the chunks that were validated (the
    session's result ringed)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from irldrive.io import atomic_write_bytes

    rows = [r for r in records if r.get("episode_return") is not None]
    steps = [r["env_steps"] for r in rows]
    # records written before the validation counted collisions have no third panel
    checked = [r for r in records if r.get("validation_collision_free") is not None]
    fig, axes = plt.subplots(
        3 if checked else 2, 1, figsize=(7, 7.5 if checked else 5.5), sharex=True, squeeze=True
    )
    ax_r, ax_c = axes[0], axes[1]
    ax_r.plot(steps, [r["episode_return"] for r in rows], color="tab:blue", label="training episodes")
    validated = [r for r in records if r.get("validation_return") is not None]
    if validated:
        _plot_candidates(ax_r, validated, "return", lambda v: v)
        ax_r.legend(loc="lower right")
    ax_r.set_ylabel("mean episode return\n(sum of w·phi)")
    ax_r.grid(alpha=0.3)
    ax_c.plot(steps, [r["collision_rate"] for r in rows], color="tab:red", label="collision rate")
    ax_c.plot(steps, [r["epsilon"] for r in rows], color="gray", linestyle="--", label="epsilon")
    ax_c.set_ylim(-0.02, 1.02)
    ax_c.set_ylabel("fraction")
    ax_c.legend(loc="upper right")
    ax_c.grid(alpha=0.3)
    if checked:
        _plot_validation_collisions(axes[2], checked)
    axes[-1].set_xlabel("environment steps")
    fig.suptitle(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


# Per candidate network of a validated chunk: its metrics.jsonl fields and how its line is drawn.
_CANDIDATES = {
    "online": (
        {"return": "validation_return", "collision_free": "validation_collision_free"},
        {"color": "tab:green", "label": "greedy, validation roads"},
    ),
    "average": (
        {"return": "average_validation_return", "collision_free": "average_validation_collision_free"},
        {"color": "tab:olive", "linestyle": ":", "label": "average of the chunk networks"},
    ),
}


def _plot_candidates(
    ax: Any, records: list[dict[str, Any]], metric: str, value: Callable[[float], float]
) -> None:
    """One line per candidate network recorded in `records` (validated chunks) of `value(metric)`,
    and a ring at the network the session kept."""
    for fields, style in _CANDIDATES.values():
        shown = [r for r in records if r.get(fields[metric]) is not None]
        if shown:
            ax.plot(
                [r["env_steps"] for r in shown],
                [value(r[fields[metric]]) for r in shown],
                marker=".",
                **style,
            )
    best = _session_result(records)
    kept_field = _CANDIDATES[best.get("validation_best") or "online"][0][metric]
    ax.scatter(
        [best["env_steps"]],
        [value(best[kept_field])],
        s=120,
        facecolors="none",
        edgecolors="black",
        label="the session's result",
        zorder=3,
    )


def _plot_validation_collisions(ax: Any, checked: list[dict[str, Any]]) -> None:
    """The share of validation episodes that ended in a collision, in percent (the online network and,
    where recorded, the average of the chunk networks), the session's result ringed."""
    _plot_candidates(ax, checked, "collision_free", lambda v: 100 * (1 - v))
    ax.set_ylim(bottom=0)
    ax.set_ylabel("validation episodes\nwith a collision (%)")
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)


def _session_result(validated: list[dict[str, Any]]) -> dict[str, Any]:
    """The validated record whose network the session kept: the last one with a `validation_best`
    (records written before that key existed: the highest return, ties the later chunk)."""
    marked = [r for r in validated if r.get("validation_best")]
    if marked:
        return marked[-1]
    return max(reversed(validated), key=lambda r: r["validation_return"])
