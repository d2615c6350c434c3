"""The ground-truth benchmark's settings (`irldrive benchmark-irl`): its own config sections (the
expert's DQN `[expert]`, starting from configs/dqn/expert.toml, and its selection
`[expert_selection]`, behaviour cloning's `[bc]`) beside the experiment's, the `--quick` budgets, and
loading both from TOML with `section.field=value` overrides. The protocol they configure is
`irldrive.groundtruth.benchmark`'s."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from irldrive.config import apply_overrides, from_dict, merge_tables, read_toml, shipped_config
from irldrive.errors import UserError
from irldrive.experiment import ExperimentConfig, refuse_unread_keys
from irldrive.groundtruth.experts import EXPERT_SELECTION, ExpertSelection, expert_dqn
from irldrive.rl.config import DQNConfig

OWN_SECTIONS = ("bc", "expert", "expert_selection")
"""Config sections of the benchmark itself; every other section is the ExperimentConfig's."""


@dataclass(frozen=True)
class BCSettings:
    """Behaviour cloning's training budget (`[bc]`)."""

    epochs: int = 20
    """Passes over the (state, action) pairs ..."""
    min_updates: int = 1000
    """... but at least this many Adam steps, so a single demonstration is still fitted."""
    batch_size: int = 256
    """Pairs per minibatch (fewer when the data holds fewer)."""
    learning_rate: float = 1e-3
    """Adam step size."""

    def __post_init__(self) -> None:
        for name in ("epochs", "min_updates", "batch_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not (self.learning_rate > 0 and math.isfinite(self.learning_rate)):
            raise ValueError(f"learning_rate must be a positive number, got {self.learning_rate!r}")

    def epochs_for(self, pairs: int) -> int:
        """Epochs over `pairs` (state, action) pairs: `epochs`, raised to reach `min_updates`."""
        batch = min(self.batch_size, pairs)
        return max(self.epochs, math.ceil(self.min_updates * batch / max(pairs, 1)))


@dataclass(frozen=True)
class BenchmarkConfig:
    """The benchmark's own settings: the expert's training (`[expert]`, a DQNConfig, and
    `[expert_selection]`) and behaviour cloning (`[bc]`)."""

    bc: BCSettings = field(default_factory=BCSettings)
    expert: DQNConfig = field(default_factory=expert_dqn)
    expert_selection: ExpertSelection = field(default_factory=lambda: EXPERT_SELECTION)


QUICK_SETTINGS = "benchmark_quick"
"""--quick: the shipped configs/benchmark_quick.toml, laid over the config."""
QUICK_DEMOS = (1, 2)
QUICK_SEEDS = 1


def load_config(
    path: Path | None, overrides: Sequence[str], *, quick: bool = False
) -> tuple[ExperimentConfig, BenchmarkConfig]:
    """The experiment config and the benchmark's own from a TOML file (None: defaults), the quick
    settings over it when `quick`, then `section.field=value` overrides. UserError on bad input,
    naming the file and field; also when the expert's discount differs from the score's (dqn.gamma)."""
    data: dict[str, Any] = read_toml(path) if path is not None else {}
    if quick:
        data = merge_tables(data, read_toml(shipped_config(QUICK_SETTINGS)))
    data = apply_overrides(data, list(overrides))
    where = str(path) if path is not None else "config"
    own = {k: data.pop(k) for k in OWN_SECTIONS if k in data}
    final = data.pop("final", {})
    if not isinstance(final, dict) or final.get("retrain", False) is not False:
        raise UserError(
            f"{where}: final.retrain must be false here: benchmark-irl scores each method's own final "
            "policy at the loop's budget, as it does the DQN on r*"
        )
    if set(final) - {"retrain"}:
        raise UserError(f"{where}: [final] is not read by benchmark-irl (no final agent is trained)")
    refuse_unread_keys(data, where)
    config = from_dict(ExperimentConfig, {**data, "final": {"retrain": False}}, where=where)
    bench = from_dict(BenchmarkConfig, own, where=where)
    if bench.expert.gamma != config.dqn.gamma:
        raise UserError(
            f"{where}: expert.gamma ({bench.expert.gamma}) differs from dqn.gamma ({config.dqn.gamma}); "
            "the expert must be optimal for the discount the score uses"
        )
    return config, bench
