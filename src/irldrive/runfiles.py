"""The names of the files a run leaves in its folder: one place, so that every writer and reader agree.

A DQN run (`irldrive train`, each IRL iteration's RL step, the final agent):
    config.toml, platform.jsonl, metrics.jsonl, checkpoints/latest.npz, q_network.npz,
    evaluation.json, figures/learning_curve.png, weights.npy
An IRL run (`irldrive irl`, `irldrive reproduce`) adds:
    demos.npz, irl_state.npz, iterations/NN/ (weights.npy, rl/), final/, table1.md, table1.csv,
    figures/*.png, report.md
"""

from __future__ import annotations

from pathlib import Path

CONFIG_FILE = "config.toml"
"""The fully resolved config of the run."""
PLATFORM_FILE = "platform.jsonl"
"""One line per start or resume: the machine and software the run computed on."""
METRICS_FILE = "metrics.jsonl"
"""One JSON record per chunk (DQN) or per iteration (IRL)."""
Q_NETWORK_FILE = "q_network.npz"
"""The run's trained (or chosen) Q-network."""
CHECKPOINT_DIR = "checkpoints"
CHECKPOINT_FILE = "latest.npz"
"""The resumable training state, in CHECKPOINT_DIR."""
EVALUATION_FILE = "evaluation.json"
"""The evaluation's figures."""
WEIGHTS_FILE = "weights.npy"
"""(n_features,) reward weights a DQN run trained on."""
DEMOS_FILE = "demos.npz"
"""The expert demonstrations of an IRL run."""
STATE_FILE = "irl_state.npz"
"""mu_E, every mu(i), w(i), t(i) of an IRL run."""
FINAL_DIR = "final"
"""The final agent's folder in an IRL run."""
REPORT_FILE = "report.md"
TABLE1_MD_FILE = "table1.md"
TABLE1_CSV_FILE = "table1.csv"
CURVE_FILE = "figures/learning_curve.png"
COLLISIONS_FIGURE = "figures/collisions.png"


def checkpoint(run_dir: Path | str) -> Path:
    """The checkpoint of a DQN run."""
    return Path(run_dir) / CHECKPOINT_DIR / CHECKPOINT_FILE


def iteration_dir(run_dir: Path | str, i: int) -> Path:
    """Folder of IRL iteration i (0 = the initial random policy)."""
    return Path(run_dir) / "iterations" / f"{i:02d}"
