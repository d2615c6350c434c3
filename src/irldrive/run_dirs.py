"""The folders of an experiment's run directory (`irldrive reproduce`, `irldrive irl`): one per stage,
each a whole run that reads its input from the folders before it.

    <run>/config.toml       the experiment's resolved config: every setting it reads
    <run>/platform.jsonl    where each command computed (`irldrive.platform_record`)
    <run>/demos/demos.npz   1. the expert's demonstrations (`irldrive reproduce` only)
    <run>/irl/              2. the IRL loop (`irldrive.irl.loop`): irl_state.npz, metrics.jsonl,
                               iterations/NN/ (weights.npy, rl/)
    <run>/final/            3. the final agent: an `irldrive train` run on the final policy's
                               weights (config.toml, weights.npy, metrics.jsonl, q_network.npz, ...)
    <run>/evaluation.json   4. the evaluation, with table1.md and table1.csv
    <run>/report.md         5. the report, with figures/
    <run>/q_network.npz     the evaluated agent's network (`irldrive play` and `render` read it)
"""

from __future__ import annotations

from pathlib import Path

CONFIG_FILE = "config.toml"
DEMOS_FILE = "demos.npz"


def demos_file(run: Path | str) -> Path:
    """The demonstrations of a run."""
    return Path(run) / "demos" / DEMOS_FILE


def irl_dir(run: Path | str) -> Path:
    """The IRL loop's folder of a run."""
    return Path(run) / "irl"


def final_dir(run: Path | str) -> Path:
    """The final agent's `irldrive train` run within a run."""
    return Path(run) / "final"
