"""What each benchmark script that writes a study does first. Nobody is at the terminal to be
asked who runs it (every write names its operator: skingrip_cli/study/audit.py), so the
benchmark names itself, unless ``$SKINGRIP_OPERATOR`` already names someone. The processes it
starts inherit the name: the CLI it times and the simulator's workers."""

from __future__ import annotations

import os

from skingrip_cli.study.audit import OPERATOR_ENV

OPERATOR = "benchmark (unattended)"


def name_the_operator() -> str:
    """``$SKINGRIP_OPERATOR``, set to :data:`OPERATOR` if it named no one."""
    if not os.environ.get(OPERATOR_ENV, "").strip():
        os.environ[OPERATOR_ENV] = OPERATOR
    return os.environ[OPERATOR_ENV]
