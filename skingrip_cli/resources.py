"""Where the shipped protocols, profiles and firmware sources are: inside the wheel, or the source checkout."""

from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def data_dir(kind: str) -> Path:
    """``protocols``, ``profiles`` or ``firmware``: the installed copy, else the checkout's top-level folder."""
    installed = _PKG / "_data" / kind
    if installed.is_dir():
        return installed
    return _PKG.parent / kind


def shipped(name_or_path: str | Path, kind: str) -> Path:
    """A file the operator named: a path as given (a YAML file, or anything that exists), else the
    shipped ``kind`` (``protocols``, ``profiles``) of that name (``pilot``, ``skingrip``), else the
    path as given (so the error names what the operator typed)."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    candidate = data_dir(kind) / f"{name_or_path}.yaml"
    return candidate if candidate.is_file() else p


def shipped_names(kind: str) -> list[str]:
    return sorted(f.stem for f in data_dir(kind).glob("*.yaml"))


def protocol_path(name: str) -> Path:
    return shipped(name, "protocols")
