"""YAML configuration files into frozen dataclasses, with errors that name file and key.

YAML is read with a safe loader only: nothing in a configuration file can execute code.
Files must be regular files (a FIFO or a device is refused before it is read), and are
capped in size, in nesting depth and in aliases (a few bytes of nested anchors must not
expand to gigabytes), and a key given twice is refused.  Unknown keys, wrong types, numbers that
are not finite and values outside a field's range (a dataclass's ``RANGES``) are refused
with one line naming the file, the dotted key and what was expected; a value quoted in an
error is cut to a short excerpt.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from pathlib import Path
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

import yaml

from drive.errors import ConfigError, UsageError
from drive.files import read_capped

T = TypeVar("T")

MAX_BYTES = 1 << 20  # a settings file is a page or two, not a megabyte
MAX_ALIASES = 32  # enough to share a block between axes; a few more expand exponentially
MAX_DEPTH = 32  # settings nest three or four levels; deeper only exhausts the parser's stack


def excerpt_text(text: str, limit: int = 60) -> str:
    """``text`` cut to ``limit`` characters."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def out_of_range(ranges: dict[str, tuple[float, float]], values: typing.Mapping[str, Any]) -> str | None:
    """The first of ``values`` (a number, or each of a list's) outside its range in
    ``ranges`` (a dataclass's ``RANGES``), said as ``key: expected ..., got ...``; else None.
    The loader says it with the file and the key's path, a dataclass built in Python alone."""
    for name, (low, high) in ranges.items():
        value = values.get(name)
        for i, v in enumerate(value if isinstance(value, list) else [value]):
            if isinstance(v, (int, float)) and not low <= v <= high:
                at = f"[{i}]" if isinstance(value, list) else ""
                return f"{name}{at}: expected a number from {low:g} to {high:g}, got {excerpt(v)}"
    return None


def excerpt(value: Any, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters."""
    return excerpt_text(repr(value), limit)


class _Loader(yaml.SafeLoader):
    """The safe loader, refusing duplicate keys and counting aliases."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self.aliases = 0
        self.depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            self.aliases += 1
            if self.aliases > MAX_ALIASES:
                raise yaml.YAMLError(f"more than {MAX_ALIASES} aliases")
        self.depth += 1
        try:
            if self.depth > MAX_DEPTH:
                raise yaml.YAMLError(f"nested deeper than {MAX_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                line = key_node.start_mark.line + 1
                raise yaml.YAMLError(f"key {excerpt(key)} given twice (line {line})")
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def load_yaml(path: str | Path) -> dict[str, Any]:
    p = Path(path)
    try:
        text = read_capped(p, "a settings file", MAX_BYTES).decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text file (UTF-8)") from None
    try:
        loader = _Loader(text)
        try:
            data = loader.get_single_data()
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        if "could not determine a constructor" in problem:
            problem = "tags are not allowed (" + problem.rsplit("2002:", 1)[-1][:40] + ")"
        raise ConfigError(f"{p}: malformed YAML{where}: {problem[:100]}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping of keys at the top level, got {type(data).__name__}")
    return data


def _describe(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is typing.Literal:
        return " or ".join(repr(a) for a in get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in get_args(tp))
    if tp is type(None):
        return "null"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    if origin is dict:
        return "a mapping"
    if origin in (list, tuple):
        return "a list"
    return getattr(tp, "__name__", str(tp))


class _Mismatch(ConfigError):
    """A value of the wrong type (as against a value of the right type that is wrong)."""


def _convert(tp: Any, value: Any, key: str, where: str) -> Any:
    origin = get_origin(tp)
    fail = _Mismatch(f"{where}: {key}: expected {_describe(tp)}, got {excerpt(value)}")
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        specific: ConfigError | None = None
        for arg in get_args(tp):
            try:
                return _convert(arg, value, key, where)
            except _Mismatch:
                continue
            except ConfigError as exc:  # the right type, a wrong value: say that
                specific = specific or exc
        raise specific or fail
    if tp is type(None):
        if value is None:
            return None
        raise fail
    if origin is typing.Literal:
        if value in get_args(tp):
            return value
        raise fail
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, dict):
            raise fail
        return build(tp, value, where, prefix=f"{key}.")
    if origin is dict:
        if not isinstance(value, dict):
            raise fail
        _, vt = get_args(tp) or (Any, Any)
        return {str(k): _convert(vt, v, f"{key}.{k}", where) for k, v in value.items()}
    if origin in (list, tuple):
        if not isinstance(value, list):
            raise fail
        (et, *_) = get_args(tp) or (Any,)
        items = [_convert(et, v, f"{key}[{i}]", where) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise fail
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise fail
    if tp is float:
        if isinstance(value, str):  # YAML 1.1 reads 1e-3 (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                raise fail from None
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ConfigError(f"{where}: {key}: expected a finite number, got {excerpt(value)}")
            return float(value)
        raise fail
    if tp is str:
        if isinstance(value, str):
            return value
        raise fail
    raise ConfigError(f"{where}: {key}: unsupported type {tp!r}")  # a bug in a schema


def build(cls: type[T], data: dict[str, Any], where: str, prefix: str = "") -> T:
    """``cls(**data)`` with every key and type checked; ``where`` names the file."""
    if not dataclasses.is_dataclass(cls):
        raise UsageError(f"{cls!r} is not a dataclass")
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in data if k not in names]
    if unknown:
        key = str(unknown[0])
        close = difflib.get_close_matches(key, names, n=3)
        known = ", ".join(sorted(names))
        hint = f"did you mean {' or '.join(close)}?" if close else f"expected one of {known}"
        raise ConfigError(f"{where}: unknown key {prefix}{key[:40]}; {excerpt_text(hint, 70)}")
    kwargs = {k: _convert(hints[k], v, f"{prefix}{k}", where) for k, v in data.items()}
    said = out_of_range(getattr(cls, "RANGES", {}), kwargs)
    if said is not None:
        raise ConfigError(f"{where}: {prefix}{said}")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {prefix.rstrip('.') or 'config'}: {str(exc)[:160]}") from None
