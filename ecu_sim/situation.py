"""What the controller's functions agree on about the driving situation (one rule each).

Torque fill (:mod:`ecu_sim.fill`) and the controller's regen/boost/anti-jerk arbitration
(:mod:`ecu_sim.controller`) both ask: is a forward gear selected, is the clutch engaged, is the
car moving, is the driver braking. The answers are defined here once.
"""

from __future__ import annotations

from ecu_sim.params import ControllerParams
from ecu_sim.signals import ControllerInputs

__all__ = ["FORWARD_GEARS", "braking", "clutch_engaged", "forward_gear", "moving"]

#: the forward gears of the 5-speed gearbox (0 neutral; reverse is not on the contract)
FORWARD_GEARS = range(1, 6)


def forward_gear(gear: int) -> bool:
    """A forward gear (1..5) is selected."""
    return gear in FORWARD_GEARS


def clutch_engaged(u: ControllerInputs, p: ControllerParams) -> bool:
    """The clutch is at or past its touch point (transmits torque)."""
    return u.clutch_position_pct <= p.clutch_touch_pct


def moving(u: ControllerInputs, p: ControllerParams) -> bool:
    """The car moves, either way: ``|v| >= standstill_speed_kmh``."""
    return abs(u.vehicle_speed_kmh) >= p.standstill_speed_kmh


def braking(u: ControllerInputs, p: ControllerParams) -> bool:
    """The driver brakes: brake switch on, or the pedal beyond its threshold."""
    return bool(u.brake_switch) or u.brake_pedal_pct > p.brake_pedal_threshold_pct
