"""Optional real-time settings of the bench process, each reported as used or not.

SCHED_FIFO priority, CPU affinity, memory locking (``mlockall``) and garbage-collector
control. None of them is required: where the process is not allowed (no CAP_SYS_NICE, a
container, another OS) the setting is reported as not used, with the reason, and the run goes
on. They are applied to the calling process and undone by :func:`restore`.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
from dataclasses import dataclass

__all__ = ["RealtimeOptions", "apply_realtime", "restore"]

_MCL_CURRENT, _MCL_FUTURE = 1, 2


@dataclass(frozen=True)
class RealtimeOptions:
    fifo_priority: int | None = None  # 1..99
    cpu: int | None = None
    mlock: bool = False
    gc_off: bool = False


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name, use_errno=True) if name else None
    except OSError:
        return None


def apply_realtime(opts: RealtimeOptions) -> dict[str, dict[str, object]]:
    """Apply what is allowed; return ``{setting: {"requested", "used", "detail"}}``."""
    report: dict[str, dict[str, object]] = {}

    def note(name: str, requested: object, used: bool, detail: str) -> None:
        report[name] = {"requested": requested, "used": used, "detail": detail}

    if opts.fifo_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(opts.fifo_priority))
            note(
                "sched_fifo", opts.fifo_priority, True, f"SCHED_FIFO priority {opts.fifo_priority}"
            )
        except (OSError, AttributeError, ValueError) as err:
            note("sched_fifo", opts.fifo_priority, False, f"not allowed: {err}")
    else:
        note("sched_fifo", None, False, "not requested (--rt-priority)")
    if opts.cpu is not None:
        try:
            os.sched_setaffinity(0, {opts.cpu})
            note("cpu_affinity", opts.cpu, True, f"pinned to CPU {opts.cpu}")
        except (OSError, AttributeError, ValueError) as err:
            note("cpu_affinity", opts.cpu, False, f"not allowed: {err}")
    else:
        note("cpu_affinity", None, False, "not requested (--cpu)")
    if opts.mlock:
        libc = _libc()
        if libc is None:
            note("mlockall", True, False, "no libc found")
        elif libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            note("mlockall", True, False, f"not allowed: {os.strerror(ctypes.get_errno())}")
        else:
            note("mlockall", True, True, "memory locked (MCL_CURRENT | MCL_FUTURE)")
    else:
        note("mlockall", False, False, "not requested (--mlock)")
    if opts.gc_off:
        gc.collect()
        gc.freeze()
        gc.disable()
        note("gc", "off", True, "collected, frozen and disabled for the run")
    else:
        note("gc", "on", False, "not requested (--no-gc)")
    return report


def restore(opts: RealtimeOptions) -> None:
    """Undo what :func:`apply_realtime` changed that matters after the run (GC)."""
    if opts.gc_off:
        gc.enable()
        gc.unfreeze()
