"""Settings dataclasses checked by one rule, whoever builds them: a file, Python or a command line.

Every settings class derives from :class:`Checked`.  Building one checks each field named
in its ``RANGES`` against its bounds and each ``Literal`` field against its choices, then
the class's own :meth:`Checked.rules` (relations between fields); each refusal is a
:class:`FieldError` that starts with the key.  :func:`from_mapping` is the loader's half: a
mapping read from a file onto the class, unknown keys, wrong types and numbers that are not
finite refused with the file and the dotted key in front of the same words.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from typing import Any, ClassVar, TypeVar, get_args, get_origin, get_type_hints

from drive.errors import ConfigError, UsageError
from drive.settings.words import describe, excerpt, excerpt_text, expected_range

T = TypeVar("T")
Ranges = dict[str, tuple[float, float]]


class FieldError(ConfigError):
    """A field's value refused; the message starts with the key, so a loader can put the
    file and the path of keys in front of it."""

    def __init__(self, key: str, text: str) -> None:
        super().__init__(f"{key}: {text}")
        self.key = key


class Checked:
    """Base of every settings dataclass: ``RANGES`` and ``Literal`` choices checked when
    one is built, then :meth:`rules`."""

    RANGES: ClassVar[Ranges] = {}

    def __post_init__(self) -> None:
        check_fields(self)
        self.rules()

    def rules(self) -> None:
        """Relations between fields, each refused as a :class:`FieldError`; none here."""


def out_of_range(ranges: Ranges, values: typing.Mapping[str, Any]) -> FieldError | None:
    """The first of ``values`` (a number, or each of a list's) outside its range in
    ``ranges``, as an error; else None."""
    for name, (low, high) in ranges.items():
        value = values.get(name)
        for i, v in enumerate(value if isinstance(value, list) else [value]):
            if isinstance(v, (int, float)) and not isinstance(v, bool) and not low <= v <= high:
                at = f"[{i}]" if isinstance(value, list) else ""
                return FieldError(f"{name}{at}", f"{expected_range(low, high)}, got {excerpt(v)}")
    return None


_CHOICES: dict[type, dict[str, tuple[Any, ...]]] = {}


def choices(cls: type) -> dict[str, tuple[Any, ...]]:
    """The ``Literal`` fields of a settings class, each with its choices (``None`` among
    them where the field may be null); read from its type hints once."""
    known = _CHOICES.get(cls)
    if known is not None:
        return known
    found: dict[str, tuple[Any, ...]] = {}
    for name, tp in get_type_hints(cls).items():
        args = get_args(tp) if get_origin(tp) in (typing.Union, types.UnionType) else (tp,)
        literals = [a for a in args if get_origin(a) is typing.Literal]
        if literals:
            found[name] = tuple(v for a in literals for v in get_args(a)) + (
                (None,) if type(None) in args else ()
            )
    _CHOICES[cls] = found
    return found


def check_fields(settings: Any) -> None:
    """Each ``Literal`` field of ``settings`` one of its choices, each field in its
    ``RANGES`` within its bounds."""
    cls = type(settings)
    for name, allowed in choices(cls).items():
        value = getattr(settings, name)
        if value not in allowed:
            said = " or ".join("null" if a is None else repr(a) for a in allowed)
            raise FieldError(name, f"expected {said}, got {excerpt(value)}")
    error = out_of_range(getattr(cls, "RANGES", {}), vars(settings))
    if error is not None:
        raise error


class _Mismatch(ConfigError):
    """A value of the wrong type (as against a value of the right type that is wrong)."""

    def __init__(self, message: str, key: str) -> None:
        super().__init__(message)
        self.key = key


def _convert(tp: Any, value: Any, key: str, where: str) -> Any:
    try:
        return _convert_any(tp, value, key, where)
    except _Mismatch as exc:
        if exc.key == key:
            raise
        raise ConfigError(str(exc)) from None  # this value's type was right, a value inside it wrong


def _convert_any(tp: Any, value: Any, key: str, where: str) -> Any:
    origin = get_origin(tp)
    fail = _Mismatch(f"{where}: {key}: expected {describe(tp)}, got {excerpt(value)}", key)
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
        return from_mapping(tp, value, where, prefix=f"{key}.")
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


def from_mapping(cls: type[T], data: dict[str, Any], where: str, prefix: str = "") -> T:
    """``cls(**data)`` with every key and type checked; ``where`` names the file, ``prefix``
    the path of keys to ``cls``."""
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
    try:
        return cls(**kwargs)
    except FieldError as exc:
        raise ConfigError(f"{where}: {prefix}{exc}") from None
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {prefix.rstrip('.') or 'config'}: {str(exc)[:160]}") from None
