"""Load YAML into plain data while remembering the line of every key path.

Validation errors then name the file, the line and the key (``effectors.skingrip.trajectories``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from skingrip_cli.errors import ConfigError

KeyPath = tuple[Any, ...]


def _plain(node: yaml.Node, path: KeyPath, lines: dict[KeyPath, int], source: Path, ctor) -> Any:
    lines[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        out: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            key = _plain(key_node, path + ("<key>",), {}, source, ctor)
            if not isinstance(key, (str, int)):
                raise ConfigError(source, [(key_node.start_mark.line + 1, dotted(path), "keys must be text")])
            if key in out:
                raise ConfigError(source, [(key_node.start_mark.line + 1, dotted(path + (key,)), "duplicate key")])
            out[key] = _plain(value_node, path + (key,), lines, source, ctor)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_plain(item, path + (i,), lines, source, ctor) for i, item in enumerate(node.value)]
    return ctor.construct_object(node, deep=True)


def dotted(path: KeyPath) -> str:
    return ".".join(str(p) for p in path)


def line_of(lines: dict[KeyPath, int], path: KeyPath) -> int | None:
    """The line of ``path``, or of its nearest ancestor that has one."""
    path = tuple(path)
    while path not in lines and path:
        path = path[:-1]
    return lines.get(path)


def load(path: str | Path) -> tuple[dict[str, Any], dict[KeyPath, int], str]:
    """Read a YAML mapping: (data, line map, raw text). Raises ConfigError for anything invalid."""
    source = Path(path)
    try:
        raw = source.read_bytes()
    except FileNotFoundError:
        raise ConfigError(source, [(None, "", "file not found")]) from None
    except IsADirectoryError:
        raise ConfigError(source, [(None, "", "is a directory, not a YAML file")]) from None
    except OSError as exc:
        raise ConfigError(source, [(None, "", f"cannot read: {exc.strerror}")]) from None
    return parse(raw, source)


def parse(raw: bytes, source: str | Path) -> tuple[dict[str, Any], dict[KeyPath, int], str]:
    """Parse YAML bytes from ``source`` (used in messages): (data, line map, text)."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(source, [(line, "", "not UTF-8 text")]) from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else None
        raise ConfigError(source, [(line, "", f"invalid YAML: {exc.problem or exc.context}")]) from None
    except yaml.YAMLError as exc:
        raise ConfigError(source, [(None, "", f"invalid YAML: {exc}")]) from None
    if node is None:
        raise ConfigError(source, [(None, "", "the file is empty")])
    if not isinstance(node, yaml.MappingNode):
        raise ConfigError(source, [(node.start_mark.line + 1, "", "the document must be a mapping of keys")])
    lines: dict[KeyPath, int] = {}
    try:
        data = _plain(node, (), lines, source, yaml.SafeLoader(""))
    except yaml.YAMLError as exc:
        raise ConfigError(source, [(None, "", f"invalid YAML value: {exc}")]) from None
    return data, lines, text


def validate(model_cls, data: dict, lines: dict[KeyPath, int], source: str | Path):
    """Validate plain data against a pydantic model; errors carry file, line and key path."""
    import pydantic

    try:
        return model_cls.model_validate(data)
    except pydantic.ValidationError as exc:
        problems = []
        for err in exc.errors():
            loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
            msg = err["msg"]
            if err["type"] == "extra_forbidden":
                msg = "unknown key"
            elif err["type"] == "missing":
                msg = "required key is missing"
            problems.append((line_of(lines, loc), dotted(loc), msg))
        raise ConfigError(source, problems) from None
