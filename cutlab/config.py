"""One way to configure cutlab: strict, typed dataclasses read from tables, one override syntax.

- :func:`load_table` reads a TOML or JSON file (by suffix) into a table.
- :func:`from_table` builds a frozen dataclass from a table, recursively and strictly: an unknown
  key, or a value of the wrong kind, is a :class:`ConfigError` naming the key (``rig.time_limit``).
  Values are coerced to the field's declared type (an integer for a float field becomes a float),
  so equal settings are equal objects. A field typed by a registry's base class (one with a
  ``subclass_for`` classmethod, e.g. the MPC's optimizers) takes the kind its table names; a class
  with an ``upgrade_table`` classmethod reads tables of its older layouts.
- :func:`parse_assignments` reads ``KEY=VALUE`` items (every command's override syntax): the value
  is a TOML literal (``30``, ``30.0``, ``true``, ``"text"``, ``[1, 2]``) or else a bare word.
- :func:`with_overrides` applies dotted-key overrides to a dataclass, coerced the same way.
- :func:`to_table` / :func:`digest`: a dataclass as plain JSON data, and the sha256 of that data,
  so ids hash typed values: ``time_limit=30`` and ``time_limit=30.0`` give the same id.

The CLI parses flags into tables and calls these once, at its boundary; library code receives the
typed objects. Library errors name config keys; the CLI says which flag sets a key
(:func:`cutlab.cli._state.fail`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import tomllib
import types
import typing
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

from cutlab.errors import InputError

T = TypeVar("T")

_TRUE = ("true", "yes", "on", "1")
_FALSE = ("false", "no", "off", "0")


class ConfigError(InputError):
    """A bad configuration value (exit code 2). ``key`` is the dotted config key, e.g. ``rig.time_limit``;
    the message starts with it."""

    def __init__(self, key: str, problem: str):
        self.key = key
        self.problem = problem
        super().__init__(f"{key}{problem}")


def load_table(path: Path | str) -> dict[str, Any]:
    """A TOML (or, for ``*.json``, JSON) file as a table; a missing or malformed file is an InputError."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, not a config file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: unreadable ({exc})") from None
    try:
        doc = json.loads(text) if path.suffix.lower() == ".json" else tomllib.loads(text)
    except (ValueError, RecursionError) as exc:  # TOMLDecodeError and JSONDecodeError are ValueErrors
        kind = "JSON" if path.suffix.lower() == ".json" else "TOML"
        raise InputError(f"{path}: not valid {kind} ({exc})") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected a table at the top level")
    return doc


def parse_value(text: str) -> Any:
    """A ``VALUE`` of ``KEY=VALUE``: a TOML literal, or else the text itself (a bare word)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_assignments(items: Iterable[str], where: str = "--param") -> dict[str, Any]:
    """``KEY=VALUE`` items as a table of dotted keys (later items win); malformed items are InputErrors
    naming ``where`` (the flag)."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"{where} {item!r}: expected KEY=VALUE")
        out[key.strip()] = parse_value(value.strip())
    return out


def flatten(table: Any, prefix: str = "") -> dict[str, Any]:
    """Nested tables as dotted keys, the inverse of :func:`nest`: ``{"robot": {"force_limit": 25}}``
    -> ``{"robot.force_limit": 25}`` (keys under ``prefix.`` when given); a value that is no table
    is ``{prefix: value}``."""
    if not isinstance(table, Mapping):
        return {prefix: table}
    out: dict[str, Any] = {}
    for k, v in table.items():
        out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def differing(tables: Sequence[Mapping[str, Any]]) -> dict[str, list[Any]]:
    """The keys of flat tables whose values differ between them (a key one lacks counts as None),
    sorted, each with its value per table."""
    keys = sorted(set().union(*tables)) if tables else []
    return {k: [t.get(k) for t in tables] for k in keys if len({repr(t.get(k)) for t in tables}) > 1}


def nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted keys as nested tables: ``{"robot.force_limit": 25}`` -> ``{"robot": {"force_limit": 25}}``."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        node = out
        *heads, last = key.split(".")
        for h in heads:
            nxt = node.setdefault(h, {})
            if not isinstance(nxt, dict):
                raise ConfigError(key, ": both a value and a table")
            node = nxt
        node[last] = value
    return out


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """A dataclass's resolved field types (resolved once per class: configs are built per trial)."""
    return typing.get_type_hints(cls)


def _kind(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def coerce(value: Any, tp: Any, key: str) -> Any:
    """``value`` as the type ``tp`` (a field's annotation), or a :class:`ConfigError` naming ``key``."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for arg in (a for a in args if a is not type(None)):
            try:
                return coerce(value, arg, key)
            except ConfigError:
                continue
        raise ConfigError(key, f" = {value!r}: expected {' or '.join(_kind(a) for a in args)}")
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        # A registry's base (e.g. the MPC's optimizers): the table, or a bare name, says which kind.
        choose = getattr(tp, "subclass_for", None)
        if choose is not None and isinstance(value, str | Mapping):
            tp, value = choose(value, key)
        if isinstance(value, Mapping):
            # A table of an older layout, read as the current one (the class knows how).
            upgrade = getattr(tp, "upgrade_table", None)
            return from_table(tp, upgrade(value) if upgrade is not None else value, key)
        raise ConfigError(key, f" = {value!r}: expected a table")
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str | int) and str(value).lower() in _TRUE + _FALSE:
            return str(value).lower() in _TRUE
        raise ConfigError(key, f" = {value!r}: expected true or false")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(key, f" = {value!r}: expected an integer")
    if tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise ConfigError(key, f" = {value!r}: expected a number")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(key, f" = {value!r}: expected a string")
    if tp is Path:
        if isinstance(value, str | Path):
            return Path(value)
        raise ConfigError(key, f" = {value!r}: expected a path")
    if origin is tuple:
        args = typing.get_args(tp)
        if isinstance(value, str) or not isinstance(value, list | tuple):
            raise ConfigError(key, f" = {value!r}: expected a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(key, f" = {value!r}: expected a list of {len(args)} values")
        return tuple(coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if origin is dict or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(key, f" = {value!r}: expected a table")
        args = typing.get_args(tp)
        if not args or args[1] is Any:
            return dict(value)
        return {k: coerce(v, args[1], f"{key}.{k}") for k, v in value.items()}
    return value


def from_table(cls: type[T], table: Mapping[str, Any], where: str) -> T:
    """The dataclass ``cls`` from a (nested) table; missing keys keep their defaults.

    Raises :class:`ConfigError` (``where.key``) on an unknown key or a value of the wrong kind; the
    dataclass's own checks (``__post_init__``) run as usual.
    """
    if not isinstance(table, Mapping):
        raise ConfigError(where, f" = {table!r}: expected a table")
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}",
                          f": unknown key (known: {', '.join(sorted(names))})")
    kwargs = {k: coerce(v, hints[k], f"{where}.{k}") for k, v in table.items()}
    return cls(**kwargs)


def with_overrides(obj: T, overrides: Mapping[str, Any], where: str) -> T:
    """A copy of the dataclass ``obj`` with dotted-key overrides (coerced as in :func:`from_table`)."""
    if not overrides:
        return obj
    hints = _hints(type(obj))
    names = {f.name for f in dataclasses.fields(obj)}  # type: ignore[arg-type]
    changes: dict[str, Any] = {}
    for head, value in nest(overrides).items():
        key = f"{where}.{head}"
        if head not in names:
            raise ConfigError(key, f": unknown key (known: {', '.join(sorted(names))})")
        current = getattr(obj, head)
        registry = getattr(hints[head], "subclass_for", None) is not None
        if registry and (isinstance(value, str) or (isinstance(value, Mapping)
                                                    and value.get("name", current.name) != current.name)):
            changes[head] = coerce(value, hints[head], key)  # another kind: its settings from its defaults
        elif dataclasses.is_dataclass(current):
            if not isinstance(value, Mapping):
                raise ConfigError(key, f" = {value!r}: a group of keys (set {head}.KEY=VALUE)")
            if registry:  # the same kind, named again
                value = {k: v for k, v in value.items() if k != "name"}
            changes[head] = with_overrides(current, value, key)
        else:
            if isinstance(value, Mapping) and typing.get_origin(hints[head]) is not dict:
                raise ConfigError(key, ": not a group of keys")
            changes[head] = coerce(value, hints[head], key)
    return dataclasses.replace(obj, **changes)  # type: ignore[type-var]


def to_table(obj: Any) -> Any:
    """A dataclass (or nested lists, tuples and dicts of them) as JSON data: tuples as lists, paths
    as strings."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_table(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): to_table(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_table(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj


def canonical_json(doc: Any) -> str:
    """Sorted, compact JSON; non-finite floats are refused (they cannot be told apart in an id)."""
    def check(x: Any) -> None:
        if isinstance(x, float) and not math.isfinite(x):
            raise InputError(f"{x!r} cannot be part of an identifier")
    _walk(doc, check)
    return json.dumps(doc, sort_keys=True, separators=(",", ":"))


def _walk(doc: Any, fn: Any) -> None:
    if isinstance(doc, dict):
        for v in doc.values():
            _walk(v, fn)
    elif isinstance(doc, list):
        for v in doc:
            _walk(v, fn)
    else:
        fn(doc)


#: Field metadata of a setting added after identifiers were in use: left at its default it stays out of
#: :func:`digest`, so that every campaign, cache entry and run named before it keeps its name.
LATER = {"digest": "unless-set"}


def _id_table(obj: Any) -> Any:
    """``to_table(obj)`` less the :data:`LATER` fields that hold their defaults."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if f.metadata.get("digest") == LATER["digest"] and value == _default_of(f):
                continue
            out[f.name] = _id_table(value)
        return out
    if isinstance(obj, Mapping):
        return {str(k): _id_table(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_id_table(v) for v in obj]
    return to_table(obj)


def _default_of(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def digest(obj: Any) -> str:
    """sha256 (hex) of the canonical JSON of ``to_table(obj)``: equal typed settings, equal digest
    (a :data:`LATER` field left at its default is not part of it)."""
    return hashlib.sha256(canonical_json(_id_table(obj)).encode("utf-8")).hexdigest()
