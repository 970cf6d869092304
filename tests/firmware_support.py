"""The firmware tests need Debian's AVR toolchain, its Arduino core and libsimavr: skipped where
they are not installed, failed where ``SKINGRIP_REQUIRE_FIRMWARE=1`` (.ci/run installs them and
sets it, so CI never skips them)."""

from __future__ import annotations

import os

import pytest

from skingrip_cli import firmware

REQUIRED = os.environ.get("SKINGRIP_REQUIRE_FIRMWARE") == "1"
BUILD_AND_SIMULATE = (firmware.BUILD_TOOLS | firmware.SIM_TOOLS, firmware.BUILD_FILES | firmware.SIM_FILES)


def needs(tools: dict[str, str], files=None) -> None:
    gone = firmware.missing(tools, files)
    if gone and not REQUIRED:
        pytest.skip(f"not installed here: {', '.join(gone)}")
