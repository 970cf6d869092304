"""The layers of docs/architecture.md, as import-linter's contracts in pyproject.toml, hold, and
they leave no module out.

import-linter reads every import statement of the package, those inside functions too (it skips
only ``if TYPE_CHECKING:`` blocks, as configured), so a lazy import that runs upward breaks a
contract like any other. A module in no layer would escape the layers contract: every module of
the package must sit in exactly one layer (the package's ``__init__`` and ``__main__``, which
only start the command line, excepted).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import skingrip_cli

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_DIR = Path(skingrip_cli.__file__).parent


def _config() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]


def _layers() -> list[list[str]]:
    (contract,) = [c for c in _config()["contracts"] if c["type"] == "layers"]
    return [[m.strip() for m in layer.replace("|", ":").split(":")] for layer in contract["layers"]]


def _modules() -> list[str]:
    out = []
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        rel = path.relative_to(PACKAGE_DIR.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append(".".join(parts))
    return out


def _layer_of(module: str, layers: list[list[str]]) -> list[int]:
    return [i for i, layer in enumerate(layers) for m in layer if module == m or module.startswith(m + ".")]


def test_every_module_is_in_exactly_one_layer():
    layers = _layers()
    outside = {"skingrip_cli", "skingrip_cli.__main__"}
    missing = [m for m in _modules() if m not in outside and not _layer_of(m, layers)]
    twice = [m for m in _modules() if len(_layer_of(m, layers)) > 1]
    assert not missing, f"modules in no layer of pyproject.toml's [tool.importlinter] (add each to its layer): {missing}"
    assert not twice, f"modules in more than one layer: {twice}"


def test_the_store_and_the_devices_are_the_same_modules_in_both_forbidden_contracts():
    forbidden = {c["name"]: c for c in _config()["contracts"] if c["type"] == "forbidden"}
    store_first = forbidden["the store does not import the devices"]
    devices_first = forbidden["the devices do not import the store"]
    assert store_first["source_modules"] == devices_first["forbidden_modules"]
    assert store_first["forbidden_modules"] == devices_first["source_modules"]
    # together they are the store-and-devices layer, all of it
    (middle,) = [layer for layer in _layers() if "skingrip_cli.study" in layer]
    assert sorted(middle) == sorted(store_first["source_modules"] + store_first["forbidden_modules"])


def test_lint_imports_keeps_every_contract():
    lint = Path(sys.executable).with_name("lint-imports")
    run = subprocess.run([str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    assert "BROKEN" not in run.stdout and run.stdout.count("KEPT") == len(_config()["contracts"])


def test_an_upward_lazy_import_breaks_the_layers(tmp_path):
    """The contract is not vacuous: a copy of the package whose kernel imports the store inside a
    function fails it."""
    import shutil

    copy = tmp_path / "skingrip_cli"
    shutil.copytree(PACKAGE_DIR, copy, ignore=shutil.ignore_patterns("__pycache__", "review_page"))
    with open(copy / "errors.py", "a") as f:
        f.write("\n\ndef _upward():\n    from skingrip_cli.study import images  # noqa: F401\n")
    (tmp_path / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text())
    lint = Path(sys.executable).with_name("lint-imports")
    run = subprocess.run([str(lint), "--no-cache"], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                         env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert run.returncode == 1, run.stdout[-3000:] + run.stderr[-2000:]
    assert "skingrip_cli.errors -> skingrip_cli.study.images" in run.stdout
