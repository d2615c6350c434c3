"""Worlds: named sets of simulator settings that keep the feature space.

A world changes the road, the car or the traffic but never the features: the sensors (their number,
angles and targets) and the bins per sensor stay the base's, so a reward w (n_features,) learned in
one world is defined in every other. The sensor range (env_length x sensor_range_fraction) may
change; the bins then span other distances.

A world is a shipped name (`WORLDS`: adding one is one entry) or a custom spec
`name:sim.field=value,sim.field=value`, e.g. `mine:sim.speed=18,sim.car_speed_max=13`, its values
read as TOML like `--set`. Bad specs are one-line `UserError`s naming the spec.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from collections.abc import Callable
from typing import Any

from irldrive.config import differing_fields, from_dict, merge_tables, parse_override, to_dict
from irldrive.errors import UserError
from irldrive.sim.dense_traffic import harder_traffic
from irldrive.sim.params import SimParams


@dataclasses.dataclass(frozen=True)
class WorldRecipe:
    """A shipped world: what it is for, and how it changes any base SimParams."""

    description: str
    """One line for tables and help texts."""
    apply: Callable[[SimParams], SimParams]
    """base -> the world's SimParams (raises ValueError where SimParams refuses the result)."""


def _fields(**values: Any) -> Callable[[SimParams], SimParams]:
    """A recipe's `apply` that sets these SimParams fields."""
    return lambda base: dataclasses.replace(base, **values)


WORLDS: dict[str, WorldRecipe] = {
    "paper": WorldRecipe("the defaults: where the demonstrations are driven", _fields()),
    "fast": WorldRecipe("the agent at 20 m/s (the defaults: 15)", _fields(speed=20.0)),
    "gentle_steering": WorldRecipe(
        "front-wheel angle pi/18 (the defaults: pi/12): lane changes take longer",
        _fields(steer_angle=math.pi / 18),
    ),
    "dense": WorldRecipe(
        "denser, faster traffic (irldrive.sim.dense_traffic.harder_traffic)", harder_traffic
    ),
    "narrow": WorldRecipe("3.5 m lanes (the defaults: 4)", _fields(lane_width=3.5)),
}
"""The shipped worlds by name."""

FEATURE_FIELDS = ("n_sensors", "n_bins", "sensor_angles_deg", "sensor_targets")
"""The SimParams fields that define the feature layout; a world may change none of them."""


@dataclasses.dataclass(frozen=True)
class World:
    """A resolved world: its name, its simulator settings, and where they differ from the base."""

    name: str
    """The shipped name, or the name before the colon of a custom spec."""
    params: SimParams
    """The world's simulator settings."""
    overrides: tuple[tuple[str, Any], ...]
    """(field, value) of every SimParams field where `params` differs from the base, in field order
    (empty for `paper`)."""

    @property
    def spec(self) -> str:
        """A custom spec that resolves to this world from the same base ("paper:" when none differ)."""
        return f"{self.name}:" + ",".join(f"sim.{k}={_toml(v)}" for k, v in self.overrides)

    def describe(self) -> str:
        """ "name (field=value, ...)", or "name (the base settings)"."""
        fields = ", ".join(f"{k}={_toml(v)}" for k, v in self.overrides) or "the base settings"
        return f"{self.name} ({fields})"


def _toml(value: Any) -> str:
    """A field value as TOML (numbers, booleans, strings, lists of them)."""
    return json.dumps(list(value) if isinstance(value, tuple) else value)


def world_names() -> tuple[str, ...]:
    """The shipped worlds' names, in registry order."""
    return tuple(WORLDS)


_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*")
# A comma that starts the next world of a list ("fast,mine:sim.speed=18,sim.dt=0.05,dense"): one
# followed by a bare name and then a colon, another comma or the end (not a `sim.field=` assignment,
# nor a comma inside a list value).
_WORLD_BREAK = re.compile(r",(?=\s*[A-Za-z_][A-Za-z0-9_-]*\s*(?::|,|$))")
_ASSIGNMENT_BREAK = re.compile(r",(?=\s*[^,=\[\]\"']+=)")


def resolve_world(spec: str, base: SimParams) -> World:
    """The world of a shipped name or a custom spec `name:sim.field=value,...`, laid over `base`.

    UserError (one line, naming the spec) for an unknown name, a malformed spec, a field SimParams
    does not have, a value it refuses, and overrides that change the feature layout (FEATURE_FIELDS).
    """
    text = spec.strip()
    if ":" not in text:
        if text not in WORLDS:
            raise UserError(
                f"world {spec!r}: unknown (shipped: {', '.join(WORLDS)}; or give name:sim.field=value,...)"
            )
        try:
            params = WORLDS[text].apply(base)
        except ValueError as e:
            raise UserError(f"world {spec!r}: {e}") from None
        return _checked(text, params, base, spec)
    name, body = (part.strip() for part in text.split(":", 1))
    if not _NAME.fullmatch(name):
        raise UserError(f"world {spec!r}: the name before ':' must be a word (letters, digits, _ or -)")
    if name in WORLDS:
        raise UserError(f"world {spec!r}: {name!r} is a shipped world; give the custom one another name")
    if not body:
        raise UserError(f"world {spec!r}: no overrides after ':' (expected sim.field=value,...)")
    updates: dict[str, Any] = {}
    for item in _ASSIGNMENT_BREAK.split(body):
        if "=" not in item:
            raise UserError(f"world {spec!r}: {item.strip()!r} is not sim.field=value")
        try:
            path, value = parse_override(item)
        except UserError:
            raise UserError(f"world {spec!r}: {item.strip()!r} is not sim.field=value") from None
        if len(path) != 2 or path[0] != "sim":
            raise UserError(f"world {spec!r}: {item.strip()!r} must set a simulator field, sim.field=value")
        if path[1] in updates:
            raise UserError(f"world {spec!r}: sim.{path[1]} is set twice")
        updates[path[1]] = value
    params = from_dict(SimParams, merge_tables(to_dict(base), updates), where=f"world {spec!r}: sim")
    return _checked(name, params, base, spec)


def _checked(name: str, params: SimParams, base: SimParams, spec: str) -> World:
    """The World, or a UserError if `params` lays the features out otherwise than `base`."""
    if params.n_features != base.n_features:
        raise UserError(
            f"world {spec!r}: changes the feature space ({base.n_features} -> {params.n_features} "
            "features); a world may not change the sensors or the bins"
        )
    changed = [f for f in FEATURE_FIELDS if _layout(params, f) != _layout(base, f)]
    if changed:
        raise UserError(
            f"world {spec!r}: changes the feature space ({', '.join(changed)}); a world may not change "
            "the sensors or the bins"
        )
    overrides = tuple((f, getattr(params, f)) for f in differing_fields(base, params))
    return World(name=name, params=params, overrides=overrides)


def _layout(params: SimParams, field: str) -> Any:
    """A feature-layout field, with the empty sensor_targets spelt out ("all" for every sensor)."""
    if field == "sensor_targets":
        return tuple(params.sensor_target(k) for k in range(params.n_sensors))
    return getattr(params, field)


def resolve_worlds(specs: str, base: SimParams) -> tuple[World, ...]:
    """A comma-separated list of worlds, e.g. "fast,dense" or "fast,mine:sim.speed=18,sim.dt=0.05";
    UserError for an empty list or a world named twice (and whatever `resolve_world` refuses)."""
    parts = [p.strip() for p in _WORLD_BREAK.split(specs)]
    if not any(parts) or not all(parts):
        raise UserError(f"worlds {specs!r}: expected a comma-separated list of worlds")
    worlds = tuple(resolve_world(p, base) for p in parts)
    names = [w.name for w in worlds]
    twice = next((n for n in names if names.count(n) > 1), None)
    if twice is not None:
        raise UserError(f"worlds {specs!r}: world {twice!r} is named twice")
    return worlds
