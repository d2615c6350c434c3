"""IRL methods behind one interface (`IRLMethod`), found by name in one registry.

To add a method: write one module here with a frozen dataclass implementing `IRLMethod` (its one
field an `IRLProblem`), and add one line to `REGISTRY`. `irl.method` in a config, `irldrive irl` and
`irldrive benchmark-irl --methods` then know it. A method with settings of its own takes them as a
second field, `settings`, read from the config's `[irl.NAME]` table (`IRLConfig.method_settings`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from irldrive.errors import UserError
from irldrive.irl.methods.adversarial import Adversarial
from irldrive.irl.methods.base import FINAL_CHOICES, IRLMethod, IRLProblem, Update
from irldrive.irl.methods.max_margin import MaxMargin
from irldrive.irl.methods.mwal import MWAL
from irldrive.irl.methods.projection import Projection

REGISTRY: dict[str, Callable[[IRLProblem], IRLMethod]] = {
    "projection": Projection,
    "max_margin": MaxMargin,
    "mwal": MWAL,
    "adversarial": Adversarial,
}
"""Every IRL method by name, in the order tables list them."""


def method_names() -> tuple[str, ...]:
    """The registered names, in the registry's order."""
    return tuple(REGISTRY)


def get_method(name: str, problem: IRLProblem | None = None, settings: object | None = None) -> IRLMethod:
    """The method registered as `name`, set up for `problem` (default: the paper's) and, for a method
    with settings of its own (a `settings` field: the adversarial one's `DiscriminatorSettings`),
    `settings` (default: its defaults); an unknown name is a UserError naming the known ones."""
    if name not in REGISTRY:
        raise UserError(f"unknown IRL method {name!r} (known: {', '.join(sorted(REGISTRY))})")
    method = REGISTRY[name](IRLProblem() if problem is None else problem)
    return method if settings is None else dataclasses.replace(method, settings=settings)  # type: ignore[type-var]


__all__ = [
    "FINAL_CHOICES",
    "MWAL",
    "REGISTRY",
    "Adversarial",
    "IRLMethod",
    "IRLProblem",
    "MaxMargin",
    "Projection",
    "Update",
    "get_method",
    "method_names",
]
