"""Optional real-time settings of the bench process, each reported as used or not.

SCHED_FIFO priority, CPU affinity, memory locking (``mlockall``), garbage-collector
control and the busy-wait clock (``spin``: the loop never sleeps between ticks, it polls the
clock on one core it pins itself to; the tick starts within microseconds of its deadline
instead of a scheduler wake-up's ~0.1-1 ms, and that core is 100 % busy for the run).
``spin`` and SCHED_FIFO exclude each other: a real-time thread that never sleeps starves its
core's kernel threads until the kernel's RT throttling (``sched_rt_runtime_us``, 95 % by
default) stops it for 50 ms every second, far worse than the lateness it removes.

None of them is required: where the process is not allowed (no CAP_SYS_NICE, a container,
another OS) the setting is reported as not used, with the reason, and the run goes
on. They are applied to the calling process and undone by :func:`restore`.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
from dataclasses import dataclass

from hil.errors import ConfigError

__all__ = ["RealtimeOptions", "apply_realtime", "restore"]

_MCL_CURRENT, _MCL_FUTURE = 1, 2
#: what apply_realtime changed and restore puts back (one run at a time per process)
_saved: dict[str, set[int]] = {}


@dataclass(frozen=True)
class RealtimeOptions:
    fifo_priority: int | None = None  # 1..99
    cpu: int | None = None
    mlock: bool = False
    gc_off: bool = False
    #: busy-wait between ticks, pinned to one core (``cpu``, else the last allowed one)
    spin: bool = False

    def __post_init__(self) -> None:
        if self.spin and self.fifo_priority is not None:
            raise ConfigError(
                "--spin with --rt-priority: a SCHED_FIFO thread that never sleeps trips the "
                "kernel's RT throttling (stalls of 50 ms each second); use one or the other"
            )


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
    cpu = opts.cpu
    if cpu is None and opts.spin and hasattr(os, "sched_getaffinity"):
        cpu = max(os.sched_getaffinity(0))  # spinning: on one core, not migrating
    if cpu is not None:
        try:
            _saved["affinity"] = os.sched_getaffinity(0)
            os.sched_setaffinity(0, {cpu})
            why = "" if opts.cpu is not None else " (for --spin)"
            note("cpu_affinity", cpu, True, f"pinned to CPU {cpu}{why}")
        except (OSError, AttributeError, ValueError) as err:
            note("cpu_affinity", cpu, False, f"not allowed: {err}")
    else:
        note("cpu_affinity", None, False, "not requested (--cpu)")
    if opts.spin:
        note("spin", True, True, "busy-wait clock: one core 100 % busy, no sleep between ticks")
    else:
        note("spin", False, False, "not requested (--spin)")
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
    """Undo what :func:`apply_realtime` changed that matters after the run: the GC and the
    CPU affinity (a process that goes on after the run, e.g. a test session, gets its cores
    back)."""
    if opts.gc_off:
        gc.enable()
        gc.unfreeze()
    before = _saved.pop("affinity", None)
    if before is not None:
        try:
            os.sched_setaffinity(0, before)
        except OSError:  # pragma: no cover - the set it came from
            pass
