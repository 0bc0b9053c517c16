"""Plant-side inverter: torque-command watchdog, plausibility and rate limits.

The emulated inverter applies the motor controller's torque command only while it is fresh
and valid. A stale command (no valid frame within ``timeout_s``) or an invalid one (CRC,
counter, range) sets the applied torque to zero at once; it is applied again only after
``recovery_frames`` consecutive valid frames. On top of that the bench enforces its own
plausibility limit and rate limit on the command (bench safety for real ECUs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from dbc import InvState as InverterState

__all__ = [
    "InverterState",
    "WatchdogParams",
    "WatchdogState",
    "watchdog_on_frame",
    "watchdog_on_reject",
    "watchdog_step",
]


@dataclass(frozen=True)
class WatchdogParams:
    timeout_s: float = 0.03
    recovery_frames: int = 3
    torque_limit_nm: float = 60.0
    rate_limit_nm_s: float = 20000.0

    def __post_init__(self) -> None:
        if not 0.0 < self.timeout_s <= 10.0:
            raise ValueError(f"WatchdogParams.timeout_s = {self.timeout_s} outside (0, 10] s")
        if not 1 <= self.recovery_frames <= 1000:
            raise ValueError("WatchdogParams.recovery_frames outside 1..1000")
        if not 0.0 <= self.torque_limit_nm <= 1000.0:
            raise ValueError("WatchdogParams.torque_limit_nm outside 0..1000 Nm")
        if not self.rate_limit_nm_s > 0.0:
            raise ValueError("WatchdogParams.rate_limit_nm_s must be > 0")


@dataclass(frozen=True)
class WatchdogState:
    command_nm: float = 0.0
    enable: bool = False
    last_valid_s: float = -math.inf
    valid_run: int = 0
    tripped: bool = True
    applied_nm: float = 0.0
    rejects: int = 0
    trips: int = 0
    trip_time_s: float | None = None
    implausible: int = 0


def watchdog_on_frame(
    s: WatchdogState, p: WatchdogParams, *, torque_nm: float, enable: bool, t_s: float
) -> WatchdogState:
    """A valid torque-command frame arrived at ``t_s``."""
    run = s.valid_run + 1
    implausible = s.implausible
    if not math.isfinite(torque_nm) or abs(torque_nm) > p.torque_limit_nm:
        implausible += 1
        torque_nm = (
            0.0 if not math.isfinite(torque_nm) else math.copysign(p.torque_limit_nm, torque_nm)
        )
    tripped = s.tripped and run < p.recovery_frames
    # positional: once per torque frame, twice as fast as ``replace``
    return WatchdogState(
        torque_nm,
        enable,
        t_s,
        run,
        tripped,
        s.applied_nm,
        s.rejects,
        s.trips,
        s.trip_time_s,
        implausible,
    )


def watchdog_on_reject(s: WatchdogState, p: WatchdogParams, *, t_s: float) -> WatchdogState:
    """An invalid torque-command frame (CRC, counter, range, DLC) arrived: trip at once."""
    trips = s.trips + (0 if s.tripped else 1)
    return replace(
        s,
        valid_run=0,
        tripped=True,
        rejects=s.rejects + 1,
        trips=trips,
        trip_time_s=t_s if not s.tripped else s.trip_time_s,
    )


def watchdog_step(
    s: WatchdogState, p: WatchdogParams, *, t_s: float, dt_s: float
) -> tuple[WatchdogState, InverterState]:
    """Check freshness at ``t_s`` and produce the torque to apply (rate limited)."""
    if not s.tripped and t_s - s.last_valid_s > p.timeout_s:
        s = replace(s, tripped=True, valid_run=0, trips=s.trips + 1, trip_time_s=t_s)
    target = s.command_nm if (s.enable and not s.tripped) else 0.0
    if s.tripped:
        applied = 0.0  # stale or invalid: zero at once, no ramp
    else:
        step = p.rate_limit_nm_s * dt_s
        applied = min(max(target, s.applied_nm - step), s.applied_nm + step)
    if applied != s.applied_nm:
        s = replace(s, applied_nm=applied)
    if s.tripped:
        state = InverterState.WATCHDOG_ZERO
    elif s.enable:
        state = InverterState.RUNNING
    else:
        state = InverterState.READY
    return s, state
