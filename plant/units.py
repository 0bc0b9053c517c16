"""Unit conversions used across the project (one definition each)."""

from __future__ import annotations

import math

__all__ = ["KMH_PER_M_S", "RAD_S_PER_RPM", "RPM_PER_RAD_S"]

#: rad/s in one rev/min: omega = n * 2 pi / 60
RAD_S_PER_RPM: float = math.pi / 30.0
#: rev/min in one rad/s
RPM_PER_RAD_S: float = 30.0 / math.pi
#: km/h in one m/s
KMH_PER_M_S: float = 3.6
