"""Real-time scheduling (a HIL rig runs its real-time processes at real-time priority): ``AFR_HIL_RT_PRIORITY``
= 1..99 puts the process under SCHED_FIFO at that priority before it starts any thread (threads inherit it), so
that a loaded machine does not delay the 10 ms sensor-to-injector path; unset or 0 = normal scheduling. Needs
CAP_SYS_NICE (root); without it the process runs normally and says why. Read by the CAN bridge, the CAN link,
the virtual ECU, and, in real time, the plant, the stoich injector, the controller and the input node (they wait
in the executor between steps, never spin, so a FIFO priority cannot starve the machine)."""
from __future__ import annotations

import os

ENV = "AFR_HIL_RT_PRIORITY"


def apply_from_env(env=None) -> str:
    """Apply ``AFR_HIL_RT_PRIORITY``; returns what happened (for the log)."""
    raw = (os.environ if env is None else env).get(ENV, "").strip()
    if not raw or raw == "0":
        return ""
    try:
        prio = int(raw)
    except ValueError:
        return f"{ENV}={raw!r} is not an integer: normal scheduling"
    if not 1 <= prio <= 99:
        return f"{ENV}={prio} outside 1..99: normal scheduling"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except (PermissionError, OSError, AttributeError) as exc:
        return f"SCHED_FIFO {prio} not permitted ({exc}): normal scheduling"
    return f"SCHED_FIFO priority {prio}"
