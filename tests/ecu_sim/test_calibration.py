"""The calibration page: one definition per ControllerParams field; checked, logged writes."""

from __future__ import annotations

import struct
from dataclasses import fields

import pytest

from ecu_sim.calibration import (
    CAL_BASE,
    CALIBRATION,
    AsamType,
    CalibrationPage,
    WriteError,
    parameter,
)
from ecu_sim.params import _RANGES, ControllerParams


def test_every_controller_parameter_is_on_the_page_once_without_overlap():
    assert [p.name for p in CALIBRATION] == [f.name for f in fields(ControllerParams)]
    end = CAL_BASE
    for p in CALIBRATION:
        assert p.address >= end, p  # no overlap, in order
        assert p.address % p.asam_type.size == 0, p  # natural alignment
        end = p.end
    for name, (lo, hi) in _RANGES.items():
        p = parameter(name)
        assert (p.lower, p.upper) == (lo, hi)
    assert parameter("fill_enabled").asam_type is AsamType.UBYTE
    assert parameter("antijerk_gain_nms_rad").count == 5
    assert parameter("antijerk_gain_nms_rad").unit == "Nm s/rad"
    assert parameter("fill_handback_rate_nm_s").unit == "Nm/s"
    assert parameter("recovery_valid_steps").asam_type is AsamType.ULONG


def test_image_round_trips_the_defaults_in_single_precision():
    page = CalibrationPage()
    img = page.image()
    p = parameter("antijerk_highpass_tau_s")
    off = p.address - CAL_BASE
    assert struct.unpack("<f", img[off : off + 4])[0] == pytest.approx(0.3, rel=1e-7)
    assert page.read(CAL_BASE + len(img) - 1, 2) is None  # past the end


def test_accepted_write_changes_params_and_is_logged():
    page = CalibrationPage()
    assert page.set("fill_handback_rate_nm_s", 120.0, t_s=1.5) is None
    assert page.params.fill_handback_rate_nm_s == 120.0
    w = page.log[-1]
    assert w.error is None and w.t_s == 1.5
    assert w.changes == (("fill_handback_rate_nm_s", 200.0, 120.0),)
    assert "200.0 -> 120.0" in w.describe()


@pytest.mark.parametrize(
    ("name", "value", "why"),
    [
        ("fill_handback_rate_nm_s", 1e9, "outside [1, 100000]"),
        ("fill_handback_rate_nm_s", float("nan"), "not a finite number"),
        ("antijerk_enabled", 2, "must be 0 or 1"),
        ("recovery_valid_steps", 0, "outside [1, 100000]"),
        # a cross-field rule of ControllerParams: touch < shift detect < open
        ("clutch_touch_pct", 40.0, "must be <"),
    ],
)
def test_out_of_range_write_refused_params_unchanged_and_logged(name, value, why):
    page = CalibrationPage()
    before = page.params
    err = page.set(name, value, t_s=2.0)
    assert err is not None and err[0] is WriteError.OUT_OF_RANGE
    assert why in err[1]
    assert page.params is before
    assert page.log[-1].error is not None and why in page.log[-1].error


def test_limits_themselves_are_accepted_despite_float32_rounding():
    page = CalibrationPage()
    # 0.001 and 10.0 are the limits of timeout_engine_s; float32(0.001) != 0.001
    assert page.set("timeout_engine_s", 0.001, 0.0) is None
    assert page.params.timeout_engine_s == 0.001
    assert page.set("timeout_engine_s", 10.0, 0.0) is None


def test_write_spanning_two_parameters_and_padding():
    page = CalibrationPage()
    a, b = parameter("timeout_engine_s"), parameter("timeout_transmission_s")
    assert b.address == a.end
    assert page.write(a.address, struct.pack("<ff", 0.02, 0.03), 0.0) is None
    assert page.params.timeout_engine_s == pytest.approx(0.02, rel=1e-7)
    assert page.params.timeout_transmission_s == pytest.approx(0.03, rel=1e-7)
    # a bool is one byte: the bytes after the last bools up to the next aligned value are padding
    gaps = [(p.end, q.address) for p, q in zip(CALIBRATION, CALIBRATION[1:]) if q.address > p.end]
    assert gaps, "layout has no padding to test"
    err = page.write(gaps[0][0], b"\x00", 0.0)
    assert err is not None and err[0] is WriteError.PADDING
    err = page.write(CAL_BASE - 4, b"\x00" * 4, 0.0)
    assert err is not None and err[0] is WriteError.OUT_OF_PAGE


def test_partial_write_of_an_array_element():
    page = CalibrationPage()
    gains = parameter("antijerk_gain_nms_rad")
    assert page.write(gains.address + 8, struct.pack("<f", 20.0), 0.0) is None
    assert page.params.antijerk_gain_nms_rad == (60.0, 36.0, 20.0, 15.0, 12.0)
