"""The loop's scheduling: real-time priority while it runs.

On a machine with two cores, the loop shares them with whatever else runs: a browser showing
the live view, the simulated bench's renderer, an editor. At normal priority the control
thread then waits, runnable, for a core, and the link and capture threads are preempted while
they hold the interpreter lock it needs; together that is most of the host time's tail
(docs/view.md gives the figures, tools/view_cost.py measures them). Under SCHED_FIFO a
thread takes a core from any normally scheduled thread as soon as it is runnable, and the
threads it starts inherit the policy. As ros2_control's controller manager does, the loop
asks for it and, where the system does not permit it, runs on at normal priority and says
why.

The priority stays below the kernel's threaded interrupt handlers (50), which carry the USB
serial adapter's and the Bluetooth dongle's traffic, the commands' own path.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

HOW_TO_ALLOW = ("allow it with an rtprio limit, e.g. '@dialout - rtprio 10' in "
                "/etc/security/limits.d/gpibot.conf (docs/run.md)")


@contextmanager
def realtime(priority: int) -> Iterator[str]:
    """Run the calling thread at SCHED_FIFO `priority` (1..99) inside the block where the
    system permits it (root, CAP_SYS_NICE, or an rtprio limit of at least `priority`), and
    give the thread its previous scheduling back after. Yields what the thread got, for the
    session's messages: "real-time (SCHED_FIFO, priority N)" or "normal (why)". With
    `priority` 0 the thread is left as it is."""
    if priority <= 0:
        yield "normal (realtime_priority is 0)"
        return
    if not hasattr(os, "sched_setscheduler"):
        yield "normal (real-time scheduling is not available on this platform)"
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        # pid 0 is the calling thread on Linux, not the whole process.
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        yield f"normal (real-time priority {priority} is not permitted: {HOW_TO_ALLOW})"
        return
    try:
        yield f"real-time (SCHED_FIFO, priority {priority})"
    finally:
        os.sched_setscheduler(0, policy, param)
