"""Online shift metrics: torque hole, fill ratio, jerk and shuffle, with bounded memory.

Definitions (all reported in the run summary and the report):

* shift window: from the TCU leaving IDLE to its return to IDLE; the post window is the
  ``post_s`` after it (or until the next shift starts);
* reference torque ``T_ref``: mean output-shaft torque (into the final drive, gearbox plus
  motor) over the ``pre_s`` before the shift starts;
* hole depth: ``T_ref - min T_os`` in the window; hole area: ``int max(0, T_ref - T_os) dt``;
  hole duration: time in the window with ``T_os < T_ref - 0.1 |T_ref|``;
* fill ratio: over the clutch-open phase (release travel >= ``open_pct``),
  ``int T_motor dt / int min(T_envelope, max(T_ref, 0)) dt`` -- how much of what the motor
  envelope allows was delivered;
* peak jerk: ``max |d a_f / dt|`` over window and post window, ``a_f`` the longitudinal
  acceleration low-passed at ``jerk_filter_hz`` (comfort band);
* shuffle: the output-shaft torque in the post window minus its straight-line trend; its RMS,
  and the decay time after which it stays below 10 % of its peak;
* peak excess deceleration (trace scenarios): ``max (a_target - a_f)`` over window and post
  window, ``a_target`` the slope of the driven speed trace: how much harder than the trace
  asks the car decelerates through the shift (the down-shift jolt).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = ["ShiftMetrics", "ShiftMonitor"]


@dataclass(frozen=True)
class ShiftMetrics:
    """One shift's outcome (definitions above); a value is None where it is undefined."""

    from_gear: int
    to_gear: int
    start_s: float
    end_s: float
    reference_torque_nm: float | None
    hole_depth_nm: float | None
    hole_duration_s: float | None
    hole_area_nms: float | None
    fill_ratio: float | None
    peak_jerk_m_s3: float | None
    shuffle_rms_nm: float | None
    shuffle_decay_s: float | None
    peak_excess_decel_m_s2: float | None = None

    def as_dict(self) -> dict[str, float | int | None]:
        return asdict(self)


class ShiftMonitor:
    """Fed once per tick; keeps only the samples of the shift being measured."""

    def __init__(
        self,
        dt_s: float,
        *,
        pre_s: float = 0.2,
        post_s: float = 1.5,
        open_pct: float = 90.0,
        jerk_filter_hz: float = 10.0,
    ) -> None:
        self.dt_s = dt_s
        self.post_s = post_s
        self.open_pct = open_pct
        self._pre: deque[float] = deque(maxlen=max(1, int(round(pre_s / dt_s))))
        self._alpha = 1.0 - math.exp(-2 * math.pi * jerk_filter_hz * dt_s)
        self._a_f = 0.0
        self._v_prev: float | None = None
        self._a_prev = 0.0
        self._active: dict[str, Any] | None = None
        self._post: dict[str, Any] | None = None
        self.shifts: list[ShiftMetrics] = []

    def feed(
        self,
        t_s: float,
        *,
        in_shift: bool,
        gear_from: int,
        gear_to: int,
        output_torque_nm: float,
        vehicle_speed_m_s: float,
        motor_torque_nm: float,
        motor_envelope_nm: float,
        clutch_pct: float,
        target_accel_m_s2: float | None = None,
    ) -> None:
        # filtered acceleration and jerk
        if self._v_prev is None:
            self._v_prev = vehicle_speed_m_s
        a = (vehicle_speed_m_s - self._v_prev) / self.dt_s
        self._v_prev = vehicle_speed_m_s
        a_f = self._a_f + self._alpha * (a - self._a_f)
        jerk = (a_f - self._a_f) / self.dt_s
        self._a_f = a_f
        excess = None if target_accel_m_s2 is None else target_accel_m_s2 - a_f

        if in_shift and self._active is None:
            if self._post is not None:
                self._close_post()
            t_ref = sum(self._pre) / len(self._pre) if self._pre else output_torque_nm
            self._active = {
                "from": gear_from,
                "to": gear_to,
                "start": t_s,
                "ref": t_ref,
                "min": output_torque_nm,
                "area": 0.0,
                "dur": 0.0,
                "jerk": 0.0,
                "motor": 0.0,
                "allowed": 0.0,
                "excess": None,
            }
        if self._active is not None:
            s = self._active
            s["to"] = gear_to if gear_to else s["to"]
            if not in_shift:
                self._post = {
                    "shift": s,
                    "end": t_s,
                    "t": [],
                    "y": [],
                    "jerk": s["jerk"],
                    "excess": s["excess"],
                }
                self._active = None
            else:
                ref = s["ref"]
                s["min"] = min(s["min"], output_torque_nm)
                s["area"] += max(0.0, ref - output_torque_nm) * self.dt_s
                if output_torque_nm < ref - 0.1 * abs(ref):
                    s["dur"] += self.dt_s
                s["jerk"] = max(s["jerk"], abs(jerk))
                if excess is not None:
                    s["excess"] = excess if s["excess"] is None else max(s["excess"], excess)
                if clutch_pct >= self.open_pct:
                    s["motor"] += motor_torque_nm * self.dt_s
                    s["allowed"] += min(motor_envelope_nm, max(ref, 0.0)) * self.dt_s
        if self._post is not None:
            p = self._post
            p["t"].append(t_s)
            p["y"].append(output_torque_nm)
            p["jerk"] = max(p["jerk"], abs(jerk))
            if excess is not None:
                p["excess"] = excess if p["excess"] is None else max(p["excess"], excess)
            if t_s - p["end"] >= self.post_s:
                self._close_post()
        if not in_shift:
            self._pre.append(output_torque_nm)

    def _close_post(self) -> None:
        p = self._post
        assert p is not None
        self._post = None
        s = p["shift"]
        t = np.asarray(p["t"])
        y = np.asarray(p["y"])
        rms = decay = 0.0
        if t.size > 10:
            trend = np.polyval(np.polyfit(t - t[0], y, 1), t - t[0])
            o = y - trend
            rms = float(np.sqrt(np.mean(o**2)))
            peak = float(np.max(np.abs(o)))
            above = np.nonzero(np.abs(o) > 0.1 * peak)[0]
            decay = float(t[above[-1]] - p["end"]) if above.size else 0.0
        fill = s["motor"] / s["allowed"] if s["allowed"] > 0 else float("nan")
        self.shifts.append(
            ShiftMetrics(
                from_gear=s["from"],
                to_gear=s["to"],
                start_s=s["start"],
                end_s=p["end"],
                reference_torque_nm=s["ref"],
                hole_depth_nm=s["ref"] - s["min"],
                hole_duration_s=s["dur"],
                hole_area_nms=s["area"],
                fill_ratio=fill,
                peak_jerk_m_s3=p["jerk"],
                shuffle_rms_nm=rms,
                shuffle_decay_s=decay,
                peak_excess_decel_m_s2=p["excess"],
            )
        )

    def finish(self) -> list[ShiftMetrics]:
        """Close a post window still open at the end of the run."""
        if self._post is not None:
            self._close_post()
        return self.shifts
