"""Output limits: motor envelope, battery power bounds, rate limit, the chain's reasons."""

from __future__ import annotations

import math

import pytest

from ecu_sim import ControllerParams, LimitReason
from ecu_sim.limits import (
    Limits,
    battery_torque_bounds_nm,
    hard_limits,
    limit_torque,
    motor_envelope_nm,
    rate_limit,
)

P = ControllerParams()
RPM = math.pi / 30.0


@pytest.mark.parametrize(
    "rpm, expected",
    [
        (0.0, 54.0),
        (1000.0, 54.0),
        (1768.0, 54.0),
        (3000.0, 10_000.0 / (3000.0 * RPM)),  # 31.8 Nm: constant power
        (5000.0, 10_000.0 / (5000.0 * RPM)),
        (5900.0, 10_000.0 / (5900.0 * RPM) * 0.5),  # half-way down the overspeed taper
        (6000.0, 0.0),
        (7000.0, 0.0),
        (-3000.0, 10_000.0 / (3000.0 * RPM)),  # both directions
    ],
)
def test_envelope(rpm, expected):
    assert motor_envelope_nm(rpm * RPM, P) == pytest.approx(expected)


def test_battery_bounds_forward_and_reverse():
    w = 200.0
    lo, hi = battery_torque_bounds_nm(w, 5.0, 2.0, P)
    assert hi == pytest.approx(5000.0 * 0.9 / w)  # motoring: P_el = T w / eta
    assert lo == pytest.approx(-2000.0 / (0.9 * w))  # generating: P_el = T w eta
    lo_r, hi_r = battery_torque_bounds_nm(-w, 5.0, 2.0, P)
    assert (lo_r, hi_r) == pytest.approx((-hi, -lo))
    # standstill: floored speed keeps the bounds finite; NaN limit gives no bound
    assert math.isfinite(battery_torque_bounds_nm(0.0, 5.0, 2.0, P)[1])
    assert battery_torque_bounds_nm(w, math.nan, 2.0, P)[1] == math.inf
    assert battery_torque_bounds_nm(w, -3.0, 2.0, P)[1] == 0.0


def test_rate_limit():
    assert rate_limit(0.0, 54.0, 15.0) == 15.0
    assert rate_limit(10.0, -54.0, 15.0) == -5.0
    assert rate_limit(10.0, 12.0, 15.0) == 12.0


def test_chain_reasons():
    lim = Limits(envelope_nm=40.0, battery_lo_nm=-10.0, battery_hi_nm=30.0)
    assert limit_torque(20.0, 20.0, 15.0, lim) == (20.0, LimitReason.NONE)
    assert limit_torque(50.0, 20.0, 15.0, lim) == (30.0, LimitReason.BATTERY_DISCHARGE)
    assert limit_torque(-50.0, -10.0, 15.0, lim) == (-10.0, LimitReason.BATTERY_CHARGE)
    assert limit_torque(35.0, 0.0, 15.0, lim) == (15.0, LimitReason.RATE)
    wide = Limits(40.0, -math.inf, math.inf)
    assert limit_torque(54.0, 40.0, 15.0, wide) == (40.0, LimitReason.ENVELOPE)
    # the envelope shrank faster than the rate limit: it still wins
    assert limit_torque(54.0, 54.0, 15.0, Limits(20.0, -99, 99)) == (20.0, LimitReason.ENVELOPE)


def test_unknown_speed_gives_no_envelope_bound():
    lim = hard_limits(math.nan, 20.0, 20.0, P)
    assert lim.envelope_nm == math.inf and lim.available_nm == 0.0
    lim = hard_limits(1000.0, 20.0, 20.0, P)
    assert lim.available_nm == 54.0
