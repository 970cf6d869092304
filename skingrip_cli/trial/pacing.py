"""How the real-time loop keeps its deadlines (issue 17, "Control-loop timing").

A tick starts at its deadline ``start + k*dt`` after a sleep. Two things in the process itself
made ticks late beyond what the bare sleep loop shows (``benchmarks/run.py`` measures both):

* The GIL. The emulators' serving threads, stretch_body's status threads and rich's refresh
  thread run Python code in the same process; a thread that holds the GIL keeps it for up to
  ``sys.getswitchinterval()`` (5 ms by default) before the waking loop gets it, up to half a
  period at 100 Hz. During the loop the interval is :data:`SWITCH_INTERVAL_S`.
* The cyclic garbage collector. A full collection walks every object the process holds (the
  profile, numpy, stretch_body, rich: tens of ms once they are all loaded) and starts when
  allocations cross a threshold, inside whichever tick allocates then. During the loop the
  objects that exist at its start are frozen out of collection (``gc.freeze``), automatic
  collection is off, and the young generation is collected in a tick's slack instead, when the
  next deadline is at least :data:`COLLECT_SLACK_S` away.

Both are restored when the loop ends, however it ends.
"""

from __future__ import annotations

import gc
import sys
import time
from contextlib import contextmanager

SWITCH_INTERVAL_S = 0.0005
COLLECT_SLACK_S = 0.002


@contextmanager
def realtime_section(enabled: bool = True):
    """The loop's process settings (above) while the block runs; nothing when not ``enabled``."""
    if not enabled:
        yield
        return
    interval, was_enabled = sys.getswitchinterval(), gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    try:
        yield
    finally:
        sys.setswitchinterval(interval)
        gc.unfreeze()
        if was_enabled:
            gc.enable()


def wait_until(deadline: float) -> None:
    """Sleep until ``deadline`` (``time.perf_counter`` seconds), collecting the young generation
    first when there is slack for it."""
    if deadline - time.perf_counter() >= COLLECT_SLACK_S and not gc.isenabled():
        gc.collect(0)
    delay = deadline - time.perf_counter()
    if delay > 0:
        time.sleep(delay)
