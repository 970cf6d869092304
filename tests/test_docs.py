"""The documentation keeps up with the code: the commands' reference is what typer generates from
the command tree (so it cannot drift), every command has its page there, the README stays short,
every relative link in the README and docs/ leads somewhere, and no tracked file cites a design
document that lives outside the repository (docs/development.md, "The commands' reference")."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import typer

from conftest import REPO
from skingrip_cli.cli.app import app

README = REPO / "README.md"
DOCS = REPO / "docs"
COMMANDS_MD = DOCS / "commands.md"
README_MAX_LINES = 150
# the environment the reference is generated in: no terminal width or colour can change it
DOCS_ENV = {"COLUMNS": "80", "NO_COLOR": "1", "TERM": "dumb"}
REGENERATE = ("PYTHONPATH=. COLUMNS=80 NO_COLOR=1 TERM=dumb "
              "typer skingrip_cli.cli.app utils docs --name skingrip --output docs/commands.md")


def _generate(out: Path) -> str:
    """docs/commands.md as typer's own docs generator writes it for this tree's code."""
    env = {**os.environ, **DOCS_ENV, "PYTHONPATH": str(REPO)}
    env.pop("FORCE_COLOR", None)
    proc = subprocess.run(
        [sys.executable, "-m", "typer", "skingrip_cli.cli.app", "utils", "docs", "--name", "skingrip", "--output", str(out)],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, f"typer's docs generator failed:\n{proc.stdout}\n{proc.stderr}"
    return out.read_text(encoding="utf-8")


# ------------------------------------------------------------------ the commands' reference


def test_the_commands_reference_is_what_the_code_generates(tmp_path):
    generated = _generate(tmp_path / "commands.md")
    assert COMMANDS_MD.is_file(), f"docs/commands.md is missing: generate it from the repository's root with\n  {REGENERATE}"
    assert COMMANDS_MD.read_text(encoding="utf-8") == generated, (
        f"docs/commands.md is not what the code generates: regenerate it from the repository's root with\n  {REGENERATE}")


def _command_paths(command: Any, path: tuple[str, ...]) -> list[tuple[str, ...]]:
    """Every command and sub-command below ``command`` (itself included), as its words: the
    click tree typer builds (typer 0.29 carries its own click, so groups are known by their
    ``commands``, as skingrip_cli/cli/app.py walks them)."""
    paths = [path]
    for name, sub in getattr(command, "commands", {}).items():
        if not getattr(sub, "hidden", False):
            paths += _command_paths(sub, (*path, name))
    return paths


def _without_page(root: Any) -> list[str]:
    """The commands of ``root``'s tree that have no heading in docs/commands.md."""
    headings = set(re.findall(r"^#+ `([^`]+)`\s*$", COMMANDS_MD.read_text(encoding="utf-8"), re.M))
    return [" ".join(p) for p in _command_paths(root, ("skingrip",)) if " ".join(p) not in headings]


def test_every_command_has_its_heading_in_the_reference():
    root = typer.main.get_command(app)
    assert len(_command_paths(root, ("skingrip",))) > 40  # the whole tree, groups and their sub-commands
    missing = _without_page(root)
    assert not missing, f"commands without their page in docs/commands.md: {missing}; regenerate it with\n  {REGENERATE}"


def test_a_command_without_its_page_is_found():
    """The check above fails for a command the reference does not have."""
    extra = typer.Typer()
    extra.command("demo")(lambda: None)
    extra.command("no-such-page")(lambda: None)
    assert _without_page(typer.main.get_command(extra)) == ["skingrip no-such-page"]


# ------------------------------------------------------------------ the README and the links


def test_the_readme_is_short():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES}): move detail to docs/"


def _pages() -> list[Path]:
    return [README, *sorted(DOCS.glob("*.md"))]


def _prose(text: str) -> str:
    """The text without its fenced code blocks and inline code (links there are not links)."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def _anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces as hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text
    text = text.replace("`", "").strip().lower()
    text = "".join(ch for ch in text if ch.isalnum() or ch in " -_")
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = re.sub(r"^```.*?^```", "", page.read_text(encoding="utf-8"), flags=re.S | re.M)
    seen: dict[str, int] = {}
    anchors = set()
    for heading in re.findall(r"^#{1,6} (.+?)\s*#*\s*$", text, re.M):
        base = _anchor(heading)
        n = seen.get(base, 0)
        seen[base] = n + 1
        anchors.add(base if n == 0 else f"{base}-{n}")
    return anchors


def _links(page: Path) -> list[str]:
    return re.findall(r"\]\(([^)\s]+)\)", _prose(page.read_text(encoding="utf-8")))


def test_the_anchor_rule():
    assert _anchor("Who did what: the audit log") == "who-did-what-the-audit-log"
    assert _anchor("The robot's computer") == "the-robots-computer"
    assert _anchor("`skingrip protocol schedule FILE --json`") == "skingrip-protocol-schedule-file---json"
    assert _anchor("On the robot: what the hardware rig does") == "on-the-robot-what-the-hardware-rig-does"


@pytest.mark.parametrize("page", _pages(), ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_leads_to_a_file_and_heading_that_exist(page):
    broken = []
    for link in _links(page):
        if re.match(r"[a-z][a-z0-9+.-]*:", link):  # https:, mailto: ...
            continue
        target, _, anchor = link.partition("#")
        path = (page.parent / target).resolve() if target else page
        if not path.exists():
            broken.append(f"{link}: no file {path}")
        elif anchor and path.suffix == ".md" and anchor not in _anchors(path):
            broken.append(f"{link}: no heading #{anchor} in {path.relative_to(REPO)}")
    assert not broken, f"{page.relative_to(REPO)}: " + "; ".join(broken)


def test_the_pages_the_readme_promises_exist():
    for name in ("operator", "rigs", "data", "performance", "development", "architecture", "commands"):
        assert (DOCS / f"{name}.md").is_file(), name
        assert f"](docs/{name}.md)" in README.read_text(encoding="utf-8"), name
    assert "## Recipes" in (DOCS / "architecture.md").read_text(encoding="utf-8")


# ------------------------------------------------------------------ nothing cites a file outside the repository


def test_no_tracked_file_mentions_the_design_document_outside_the_repository():
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    proc = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True)
    name = b"DESIGN" + b".md"  # spelled apart, so this file does not mention it
    mentions = []
    for rel in proc.stdout.decode().split("\0"):
        path = REPO / rel
        if rel and path.is_file() and name in path.read_bytes():
            mentions.append(rel)
    assert not mentions, f"tracked files mention {name.decode()}, which is not in the repository: {mentions}"
