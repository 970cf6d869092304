"""What a command that moved the real robot to a limb leaves behind when it does not end with the
tool measured away, and how the next command words it (skingrip_cli.study.toolstate)."""

from __future__ import annotations

import pytest

from skingrip_cli.study.toolstate import TOOL_FILE, clear_near_limb, left_near_limb, mark_near_limb


@pytest.mark.parametrize("command,slot,said", [
    ("trial", 2, "slot 2 attempt 1 (skingrip on P01's leg"),
    ("calibration", None, "the skingrip calibration (skingrip on P01's leg"),
    ("registration", None, "the skingrip registration (skingrip on P01's leg"),
])
def test_each_command_is_named_for_what_it_was(tmp_path, command, slot, said):
    mark_near_limb(tmp_path, command, "P01", "skingrip", "leg", slot=slot, attempt=1 if slot else None)
    near = left_near_limb(tmp_path)
    assert near is not None and near.command == command
    assert near.text().startswith(said) and near.text().endswith("it may still be on or near P01's leg")
    clear_near_limb(tmp_path)
    assert left_near_limb(tmp_path) is None and not (tmp_path / TOOL_FILE).exists()


def test_an_unreadable_file_still_counts_as_a_tool_near_a_limb(tmp_path):
    (tmp_path / TOOL_FILE).write_text("{half", encoding="utf-8")
    near = left_near_limb(tmp_path)
    assert near is not None and near.text().startswith("a command that moved the robot")

