"""Where a run keeps its files: every file name and stage folder, in one place.

An experiment's run directory (`irldrive reproduce`, `irldrive irl`), one folder per stage, each a
whole run that reads its input from the folders before it:

    <run>/config.toml       the experiment's resolved config: every setting it reads
    <run>/platform.jsonl    where each command computed (`irldrive.platform_record`)
    <run>/demos/demos.npz   1. the expert's demonstrations (`irldrive reproduce` only)
    <run>/irl/              2. the IRL loop (`irldrive.irl.loop`): irl_state.npz, metrics.jsonl,
                               iterations/NN/ (weights.npy, rl/: the RL step's DQN run)
    <run>/final/            3. the final agent: an `irldrive train` run on the final policy's
                               weights (config.toml, weights.npy, metrics.jsonl, q_network.npz, ...)
    <run>/evaluation.json   4. the evaluation, with table1.md and table1.csv
    <run>/report.md         5. the report, with figures/
    <run>/q_network.npz     the evaluated agent's network (`irldrive play` and `render` read it)

A DQN run (`irldrive train`, the final agent): config.toml, platform.jsonl, weights.npy,
metrics.jsonl, checkpoints/latest.npz, q_network.npz, evaluation.json, figures/.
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
"""(n_features,) reward weights a DQN run trained on (a linear reward's)."""
REWARD_NET_FILE = "reward_net.npz"
"""A reward network a DQN run trained on, instead of WEIGHTS_FILE (`irldrive.reward_net`)."""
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


def demos_file(run: Path | str) -> Path:
    """The demonstrations of an experiment's run."""
    return Path(run) / "demos" / DEMOS_FILE


def irl_dir(run: Path | str) -> Path:
    """The IRL loop's folder of an experiment's run."""
    return Path(run) / "irl"


def final_dir(run: Path | str) -> Path:
    """The final agent's `irldrive train` run within an experiment's run."""
    return Path(run) / FINAL_DIR


def reward_file(folder: Path | str) -> Path:
    """The reward file of a folder that holds one (an IRL iteration's, a training run's): its
    WEIGHTS_FILE, else its REWARD_NET_FILE; WEIGHTS_FILE's path when it holds neither yet."""
    folder = Path(folder)
    net = folder / REWARD_NET_FILE
    return net if net.exists() and not (folder / WEIGHTS_FILE).exists() else folder / WEIGHTS_FILE
