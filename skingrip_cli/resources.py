"""Where the shipped protocols and profiles are: inside the wheel, or the source checkout."""

from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def data_dir(kind: str) -> Path:
    """``protocols`` or ``profiles``: the installed copy, else the checkout's top-level folder."""
    installed = _PKG / "_data" / kind
    if installed.is_dir():
        return installed
    return _PKG.parent / kind


def protocol_path(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    return data_dir("protocols") / f"{name}.yaml"
