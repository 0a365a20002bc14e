"""A settings file read as YAML, safely: a mapping of keys, or one line naming the file.

YAML is read with a safe loader only: nothing in a settings file can execute code.  Files
must be regular files (a FIFO or a device is refused before it is read), and are capped in
size, in nesting depth and in aliases (a few bytes of nested anchors must not expand to
gigabytes), and a key given twice is refused.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from drive.errors import ConfigError
from drive.files import read_capped
from drive.settings.words import excerpt

MAX_BYTES = 1 << 20  # a settings file is a page or two, not a megabyte
MAX_ALIASES = 32  # enough to share a block between axes; a few more expand exponentially
MAX_DEPTH = 32  # settings nest three or four levels; deeper only exhausts the parser's stack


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


def parse_yaml(text: str, where: str) -> Any:
    """The value ``text`` holds, read by the safe loader; ``where`` names it in an error."""
    try:
        loader = _Loader(text)
        try:
            return loader.get_single_data()
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        if "could not determine a constructor" in problem:
            problem = "tags are not allowed (" + problem.rsplit("2002:", 1)[-1][:40] + ")"
        raise ConfigError(f"{where}: malformed YAML{at}: {problem[:100]}") from None


def load_yaml(path: str | Path) -> dict[str, Any]:
    """The mapping of keys in the settings file ``path`` (empty for an empty file)."""
    p = Path(path)
    try:
        text = read_capped(p, "a settings file", MAX_BYTES).decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{p}: not a text file (UTF-8)") from None
    data = parse_yaml(text, str(p))
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: expected a mapping of keys at the top level, got {type(data).__name__}")
    return data
