"""What a process that keeps time does with the interpreter (issue 17, the causes of late ticks).

Two parts of CPython, left as they are, make a paced loop late by milliseconds:

* **The GIL's switch interval** (``sys.getswitchinterval()``, 5 ms by default): a thread that
  wakes from its pacing sleep, or from a read that just got its bytes, waits for the GIL until
  the thread that holds it gives it up, for as long as the interval when that thread is busy in
  Python. In the trial's process those threads are the capacitance reader's and, on the hardware
  rig, stretch_body's own status threads (its boards' and the wrist's); in an emulator's process,
  the devices' serving threads and the physics. :data:`SWITCH_INTERVAL_S` bounds the wait at a
  fraction of a 100 Hz period.
* **The cyclic garbage collector**: an automatic collection runs inside whatever allocation
  crosses its threshold, in the middle of a tick, and a full one walks every object the process
  holds (numpy, scipy, stretch_body: tens of milliseconds). :func:`timekeeping` freezes what
  exists when the loop starts (never walked again) and turns automatic collection off;
  :func:`tidy` collects the young objects in the slack after a tick's work, where it delays
  nothing, and the middle generation every :data:`MIDDLE_EVERY` ticks. The full collection waits
  until the loop has ended (automatic collection is back on then).

An emulated board's timer, and the hardware rig's ticks, also run at real-time priority where the
system lets it (:func:`priority`): the timer stands for a microcontroller with a clock of its own;
a tick takes a core as its line arrives.

None of this changes what a tick does or what is stored, nor when a killed process's samples are on
disk (each tick is still committed as it happens).
"""

from __future__ import annotations

import gc
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

SWITCH_INTERVAL_S = 0.0005
"""The GIL's switch interval while a loop keeps time: 0.5 ms (a twentieth of a 100 Hz period)."""

PRIORITY = 10
"""The real-time (``SCHED_FIFO``) priority an emulated board's timer, and the hardware rig's ticks
(:meth:`~skingrip_cli.rig.hardware.HardwareRig.ticking`), ask for where the system lets it
(root, ``CAP_SYS_NICE`` or an ``rtprio`` limit): low among real-time threads (the kernel's own are
50 and up), above every ordinary one. Only around work that waits in the kernel, never where
something polls: the Dynamixel SDK's own reads poll the port, and at real-time priority that poll
kept a core from the threads that deliver the packet (measured on the emulated rig, 2 cores: the
motors' read back p99 72 ms at 10 Hz against 4.5 ms at ordinary priority), so the ticks' sync
read waits in ``poll`` (:func:`~skingrip_cli.rig.dynamixel.await_status`)."""

MIDDLE_EVERY = 64
"""Ticks between collections of the middle generation during a loop (the young one: every tick)."""


@contextmanager
def timekeeping(switch_interval_s: float = SWITCH_INTERVAL_S) -> Iterator[None]:
    """For the duration of a paced loop: a short GIL switch interval, what exists now frozen out
    of the collector's walks, automatic collection off (:func:`tidy` collects between ticks). All
    is as it was afterwards. Nests: an inner one changes nothing."""
    if not gc.isenabled():  # an outer loop (or the caller) keeps the collector already
        yield
        return
    interval = sys.getswitchinterval()
    gc.collect()
    gc.freeze()
    gc.disable()
    sys.setswitchinterval(min(interval, switch_interval_s))
    try:
        yield
    finally:
        sys.setswitchinterval(interval)
        gc.unfreeze()
        gc.enable()


@contextmanager
def priority(level: int = PRIORITY) -> Iterator[bool]:
    """This thread at real-time priority ``level`` while inside (yields whether the system let
    it; where not, the thread keeps its ordinary priority and runs as before). A waking thread
    at real-time priority takes a core from ordinary work at once, instead of queueing behind
    it for a few milliseconds: right for a thread that sleeps until its moment, does a little
    and sleeps again (a board's timer), wrong for one that polls."""
    old = _raise(level)
    try:
        yield old is not None
    finally:
        if old is not None:
            os.sched_setscheduler(0, *old)


def _raise(level: int):
    """This thread to ``SCHED_FIFO`` at ``level``; its old (policy, param), or None if refused
    or unsupported (or already at real-time priority)."""
    if not hasattr(os, "sched_setscheduler"):
        return None
    try:
        policy = os.sched_getscheduler(0)
        if policy in (os.SCHED_FIFO, os.SCHED_RR):
            return None
        old = (policy, os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(level))
    except OSError:  # EPERM: no real-time priority for this user
        return None
    return old


def keep_time_in_this_process(switch_interval_s: float = SWITCH_INTERVAL_S) -> None:
    """For a process whose threads stand for devices with clocks of their own (an emulator's):
    the short switch interval for the rest of its life, so a device's thread answers or prints
    on time while another thread computes."""
    sys.setswitchinterval(min(sys.getswitchinterval(), switch_interval_s))


def tidy(tick: int) -> None:
    """Collect in the slack after tick ``tick``'s work (under :func:`timekeeping`): the young
    generation each tick, the middle one every :data:`MIDDLE_EVERY`. Outside it, nothing."""
    if gc.isenabled():
        return
    gc.collect(1 if tick % MIDDLE_EVERY == 0 else 0)
