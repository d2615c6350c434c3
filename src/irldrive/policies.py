"""Policies by name: what `--policy` accepts on the command line."""

from __future__ import annotations

from pathlib import Path

from irldrive.errors import UserError
from irldrive.sim.params import SimParams
from irldrive.sim.rollout import Policy, random_policy, straight_policy

POLICY_NAMES = ("random", "straight", "scripted")


def resolve_policy(spec: str, params: SimParams) -> tuple[Policy, SimParams]:
    """`random`, `straight`, `scripted` (the default scripted expert) or the directory of a trained run.

    Returns the policy and the simulator parameters it should run with: those given for the named
    policies, those the run was trained with for a run directory.
    """
    if spec == "random":
        return random_policy, params
    if spec == "straight":
        return straight_policy, params
    if spec == "scripted":
        from irldrive.experts.scripted import ScriptedStyle, scripted_policy

        return scripted_policy(ScriptedStyle(), params), params
    path = Path(spec)
    if path.is_dir():
        from irldrive.eval.rollouts import greedy_policy_from_run

        return greedy_policy_from_run(path)
    raise UserError(f"--policy {spec!r}: expected one of {', '.join(POLICY_NAMES)} or a run directory")
