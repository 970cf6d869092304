"""Load YAML into plain data while remembering the line of every key path.

Validation errors then name the file, the line and the key (``effectors.skingrip.trajectories``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from skingrip_cli.errors import ConfigError

KeyPath = tuple[Any, ...]
_PLAIN_TAGS = ("tag:yaml.org,2002:map", "tag:yaml.org,2002:seq")


class FieldError(ValueError):
    """A validator's error about a key below the model it checks: ``loc`` is that key's path
    relative to the model (``("cream", "sections", 2)``), so the message names its line."""

    def __init__(self, loc, message: str):
        super().__init__(message)
        self.loc = tuple(loc)


MAX_DEPTH = 64  # nesting deeper than this is no protocol or profile
MAX_NODES = 100_000  # nodes after expanding aliases (a protocol has a few hundred): stops "billion laughs"


def _plain(node: yaml.Node, path: KeyPath, lines: dict[KeyPath, int], source: str | Path, ctor, budget=None, active=None) -> Any:
    budget = budget if budget is not None else [MAX_NODES]
    active = active if active is not None else set()
    line = node.start_mark.line + 1
    budget[0] -= 1
    if budget[0] < 0:
        raise ConfigError(source, [(line, dotted(path),
                                    f"the document is too large once its aliases are expanded (over {MAX_NODES} values)")])
    if len(path) > MAX_DEPTH:
        raise ConfigError(source, [(line, dotted(path[:3]) + "...", f"nested deeper than {MAX_DEPTH} levels")])
    lines.setdefault(path, line)
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)):
        if node.tag not in _PLAIN_TAGS:
            # a tagged collection (!!python/object/apply:..., !!set) would otherwise pass as plain data
            raise ConfigError(source, [(line, dotted(path), f"invalid YAML value: tag {node.tag} is not supported")])
        if id(node) in active:
            raise ConfigError(source, [(line, dotted(path), "an alias refers to the node that contains it (a recursive alias)")])
        active.add(id(node))
        try:
            if isinstance(node, yaml.MappingNode):
                out: dict[Any, Any] = {}
                for key_node, value_node in node.value:
                    key = _plain(key_node, path + ("<key>",), {}, source, ctor, budget, active)
                    shown = key_node.value if isinstance(key_node, yaml.ScalarNode) else "<key>"
                    if isinstance(key, bool):  # yes/no/on/off/true/false
                        raise ConfigError(source, [(key_node.start_mark.line + 1, dotted(path + (shown,)),
                                                    f"keys must be text: quote {key_node.value!r}, "
                                                    f"which YAML reads as {str(key).lower()}")])
                    if not isinstance(key, (str, int)):
                        raise ConfigError(source, [(key_node.start_mark.line + 1, dotted(path + (shown,)), "keys must be text")])
                    if key in out:
                        raise ConfigError(source, [(key_node.start_mark.line + 1, dotted(path + (key,)), "duplicate key")])
                    lines[path + (key,)] = key_node.start_mark.line + 1  # the key's own line, not its value's
                    out[key] = _plain(value_node, path + (key,), lines, source, ctor, budget, active)
                return out
            return [_plain(item, path + (i,), lines, source, ctor, budget, active) for i, item in enumerate(node.value)]
        finally:
            active.discard(id(node))
    try:
        value = ctor.construct_object(node, deep=True)
    except yaml.YAMLError as exc:
        raise ConfigError(source, [(line, dotted(path), f"invalid YAML value: {getattr(exc, 'problem', None) or exc}")]) from None
    except Exception as exc:  # PyYAML's constructors on values their explicit tag does not fit (!!int abc, !!float ''), 5000-digit ints
        shown = str(node.value) if len(str(node.value)) <= 30 else str(node.value)[:29] + "…"
        kind = str(node.tag).rsplit(":", 1)[-1]
        raise ConfigError(source, [(line, dotted(path),
                                    f"invalid YAML value {shown!r}: not a valid {kind} ({type(exc).__name__})")]) from None
    if isinstance(value, str):
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            raise ConfigError(source, [(line, dotted(path), "not valid Unicode text (a lone surrogate escape like \\ud800)")]) from None
    return value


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
    return parse(read(path), Path(path))


def read(path: str | Path) -> bytes:
    """A YAML file's bytes; ConfigError when it cannot be read."""
    source = Path(path)
    try:
        return source.read_bytes()
    except FileNotFoundError:
        raise ConfigError(source, [(None, "", "file not found")]) from None
    except IsADirectoryError:
        raise ConfigError(source, [(None, "", "is a directory, not a YAML file")]) from None
    except OSError as exc:
        raise ConfigError(source, [(None, "", f"cannot read: {exc.strerror}")]) from None


def parse(raw: bytes, source: str | Path) -> tuple[dict[str, Any], dict[KeyPath, int], str]:
    """Parse YAML bytes from ``source`` (used in messages): (data, line map, text)."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(source, [(line, "", "not UTF-8 text")]) from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except RecursionError:  # PyYAML composes nested collections recursively
        raise ConfigError(source, [(None, "", f"invalid YAML: nested far too deeply (more than {MAX_DEPTH} levels "
                                              "is no protocol or profile)")]) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        at = mark.line + 1 if mark else None
        raise ConfigError(source, [(at, "", f"invalid YAML: {exc.problem or exc.context}")]) from None
    except yaml.reader.ReaderError as exc:  # a control character: no mark, only a position
        line = text[: exc.position].count("\n") + 1
        what = f"U+{exc.character:04X}" if isinstance(exc.character, int) else repr(exc.character)
        raise ConfigError(source, [(line, "", f"invalid YAML: character {what} is not allowed ({exc.reason})")]) from None
    except yaml.YAMLError as exc:
        raise ConfigError(source, [(None, "", f"invalid YAML: {exc}")]) from None
    if node is None:
        raise ConfigError(source, [(1, "", "the file is empty (no keys)")])
    if not isinstance(node, yaml.MappingNode):
        raise ConfigError(source, [(node.start_mark.line + 1, "", "the document must be a mapping of keys")])
    lines: dict[KeyPath, int] = {}
    data = _plain(node, (), lines, source, yaml.SafeLoader(""))
    return data, lines, text


def _data_path(data: Any, loc: tuple) -> tuple:
    """Drop the parts of a pydantic location that are not keys of the data (the member names of
    a union, such as ``SkinGripGains``), so the key path is one the file's author wrote."""
    out: list = []
    node: Any = data
    for i, part in enumerate(loc):
        last = i == len(loc) - 1
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and not isinstance(part, bool) and 0 <= part < len(node):
            node = node[part]
        elif isinstance(part, str) and not (last and isinstance(node, dict)):
            continue  # not a key here: a union member's name
        else:
            node = None  # a missing key (the last part)
        out.append(part)
    return tuple(out)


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
            cause = (err.get("ctx") or {}).get("error")
            if isinstance(cause, FieldError):
                loc += cause.loc
                msg = str(cause)
            elif err["type"] == "value_error" and cause is not None:
                msg = str(cause)
            elif err["type"] == "extra_forbidden":
                msg = "unknown key"
            elif err["type"] == "missing":
                msg = "required key is missing"
            if loc and loc[-1] == "[key]":  # pydantic's marker for a bad dict key
                loc, msg = loc[:-1], f"invalid key: {msg}"
            loc = _data_path(data, loc)
            problems.append((line_of(lines, loc), dotted(loc), msg))
        raise ConfigError(source, problems) from None
