"""Typed frozen configs from TOML, with every field overridable as `section.field=value`.

Each section is a frozen dataclass that validates itself in `__post_init__`. Loading refuses unknown
keys and values of the wrong type, naming the file and the field, so a typo never passes silently.
The configs that ship with irldrive (the paper's experiment, the DQN presets) are TOML files in
`irldrive/configs/` (the repository's `configs/`), read by `shipped_config` and `preset`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeGuard, TypeVar

import tomli_w

from irldrive.errors import UserError

T = TypeVar("T")


def is_int(value: object) -> TypeGuard[int]:
    """An int that is not a bool, for the configs' own checks (TOML's true is no count)."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: object) -> TypeGuard[float]:
    """A finite int or float that is not a bool (TOML can spell inf and nan)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


SHIPPED_CONFIGS = Path(__file__).resolve().parent / "configs"
"""The configs that ship with irldrive, as package data: paper.toml, typed_sensors.toml, quick.toml
and dqn/*.toml (the DQN presets)."""


def shipped_config(name: str) -> Path:
    """The path of a shipped config by name without `.toml`, e.g. "paper" or "dqn/irl_step"."""
    path = SHIPPED_CONFIGS / f"{name}.toml"
    if not path.is_file():
        known = sorted(
            p.relative_to(SHIPPED_CONFIGS).with_suffix("").as_posix() for p in SHIPPED_CONFIGS.rglob("*.toml")
        )
        raise UserError(f"no shipped config {name!r} (known: {', '.join(known)})")
    return path


@functools.cache
def preset(cls: type[T], name: str, section: str) -> T:
    """The one section of a shipped preset file as a typed config, e.g.
    `preset(DQNConfig, "dqn/final_agent", "dqn")`; a preset holds that section only."""
    path = shipped_config(name)
    data = read_toml(path)
    table = data.get(section)
    if set(data) != {section} or not isinstance(table, dict):
        raise UserError(f"{path}: a preset holds one [{section}] table and nothing else")
    return from_dict(cls, table, where=f"{path} [{section}]")


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp: Any, where: str) -> Any:
    """Check (and gently convert) one TOML value against a field's annotated type."""
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, dict):
            raise UserError(f"{where}: expected a table, got {value!r}")
        return from_dict(tp, value, where=where)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, where)
            except UserError as e:
                errors.append(str(e))
        raise UserError(errors[0] if errors else f"{where}: unexpected value {value!r}")
    if origin is typing.Literal:
        if value not in typing.get_args(tp):
            allowed = ", ".join(repr(a) for a in typing.get_args(tp))
            raise UserError(f"{where}: expected one of {allowed}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise UserError(f"{where}: expected a list, got {value!r}")
        args = typing.get_args(tp)
        item_tp = args[0] if args else Any
        return tuple(_coerce(v, item_tp, f"{where}[{i}]") for i, v in enumerate(value))
    if tp is bool:
        if not isinstance(value, bool):
            raise UserError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise UserError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise UserError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], data: dict[str, Any], *, where: str) -> T:
    """Build the frozen dataclass `cls` from a (TOML) dict; unknown keys and bad types are errors.

    `where` names the source for messages, e.g. "configs/paper.toml [dqn]".
    """
    assert dataclasses.is_dataclass(cls)
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise UserError(f"{where}: unknown key {unknown[0]!r} (known keys: {', '.join(names)})")
    by_name = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for k, v in data.items():
        default = _default_of(by_name[k])
        if isinstance(v, dict) and dataclasses.is_dataclass(default):
            # A partial section starts from the field's own default (ExperimentConfig's dqn has
            # gradient_steps = 4, not DQNConfig's 1), not from the section class's defaults.
            v = merge_tables(to_dict(default), v)
        kwargs[k] = _coerce(v, hints[k], f"{where}.{k}")
    try:
        return typing.cast(T, cls(**kwargs))  # `cls` is T's class: is_dataclass narrowed its type
    except ValueError as e:
        raise UserError(f"{where}: {e}") from None


def _default_of(f: dataclasses.Field[Any]) -> Any:
    """The default value of a dataclass field (calling its factory), or None."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def merge_tables(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    """`base` with `update`'s entries on top, tables merged recursively."""
    out = dict(base)
    for k, v in update.items():
        out[k] = merge_tables(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def differing_fields(a: Any, b: Any) -> list[str]:
    """The names of the fields where two configs of one dataclass differ, in declaration order."""
    return [f.name for f in dataclasses.fields(a) if getattr(a, f.name) != getattr(b, f.name)]


def to_dict(obj: Any) -> dict[str, Any]:
    """A config as a TOML-ready dict (tuples as lists, None fields left out)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if value is None:
            continue
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file, with a one-line error naming it when it is missing or malformed."""
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise UserError(f"{path}: no such config file") from None
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"{path}: not valid TOML ({e})") from None


def parse_override(text: str) -> tuple[list[str], Any]:
    """`dqn.learning_rate=3e-4` -> (["dqn", "learning_rate"], 0.0003). The value is read as TOML,
    falling back to a bare string (so `irl.method=projection` works without quotes)."""
    if "=" not in text:
        raise UserError(f"--set {text!r}: expected section.field=value")
    key, raw = text.split("=", 1)
    path = [p for p in key.strip().split(".") if p]
    if not path:
        raise UserError(f"--set {text!r}: empty field name")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return path, value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """A copy of `data` with each `section.field=value` override applied."""
    out = _deep_copy(data)
    for text in overrides:
        path, value = parse_override(text)
        node = out
        for part in path[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise UserError(f"--set {text!r}: {part!r} is not a section")
            node = child
        node[path[-1]] = value
    return out


def table_overrides(data: dict[str, Any], prefix: str = "") -> list[str]:
    """A (TOML) dict as `section.field=value` overrides, one per value: {"irl": {"iterations": 2}} ->
    ["irl.iterations=2"]. Applying them to a config lays `data` over it."""
    out: list[str] = []
    for key, value in data.items():
        if isinstance(value, dict):
            out += table_overrides(value, f"{prefix}{key}.")
        else:
            out.append(f"{prefix}{key}={json.dumps(value)}")
    return out


def _deep_copy(data: dict[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, dict) else v for k, v in data.items()}


def write_toml(path: Path, data: dict[str, Any]) -> None:
    """Write a dict as TOML atomically."""
    from irldrive.io import atomic_write_bytes

    atomic_write_bytes(path, tomli_w.dumps(data).encode())
