"""Emulation of a Hello Robot Stretch RE1's USB boards for the unmodified stretch_body driver."""

from skingrip_cli.emulators.stretch.robot import WRIST_PITCH_RANGE_RAD, StretchBoardsEmulator

__all__ = ["StretchBoardsEmulator", "WRIST_PITCH_RANGE_RAD"]
