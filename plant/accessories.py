"""The 12 V on-board electrical load (accessories) and how the car supplies it
(docs/model.md section 2.8).

Not in the paper (whose energy flows stop at the driveline and the 96 V pack). A real car
always carries an electrical base load: engine electronics, pumps, fans, lights. Who pays
for it depends on the powertrain:

* the mild hybrid: a DC/DC converter feeds the 12 V net from the 96 V pack, so the pack
  delivers ``P_hv = P_load / eta_dcdc`` on top of the motor's power (:func:`hv_load_w`);
* the conventional car (no motor): the belt-driven alternator loads the crank with
  ``T_alt = P_load / (eta_alt omega_e)`` (:func:`alternator_torque_nm`); below
  ``alternator_cut_in_rad_s`` the torque fades linearly to zero at standstill (the
  alternator's output collapses at low speed and the 12 V battery carries the load, which
  is not modelled).

Values (off by default, ``load_w = 0``; switch on in a vehicle file's ``[accessories]``
table or with ``hil simulate --vehicle-set accessories.load_w=350``):

* ``load_w``: Commission Implementing Decision (EU) 2017/785 (eco-innovation "efficient
  12 V motor-generators"), Annex: the electrical power requirement is 350 W under
  type-approval conditions and 750 W under real-world conditions;
* ``alternator_efficiency``: the same decision's baseline alternator efficiency, 67 %;
* ``dcdc_efficiency``: chosen, 93 % (48 V/12 V automotive DC/DC converters are specified
  at about 90-95 % over their load range).

Limits: the DC/DC's draw counts against the pack's power limits before the motor's (the
motor gets what is left); at the SOC floor, where the discharge limit is zero, the pack
delivers nothing and the load is not carried (the plant flags ``battery_limited``; a real
car's 12 V battery would carry it for a while, which is not modelled). The summary's
``accessories.nominal_energy_kj`` is the load times the run's duration.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["AccessoryParams", "alternator_torque_nm", "hv_load_w"]


@dataclass(frozen=True, slots=True)
class AccessoryParams:
    """The 12 V load and its supply.

    Attributes
    ----------
    load_w:
        Electrical power the 12 V net draws (W); 0 switches the accessory load off.
    dcdc_efficiency:
        DC/DC converter efficiency (mild hybrid: the 96 V pack feeds the 12 V net).
    alternator_efficiency:
        Alternator efficiency, belt included (conventional car).
    alternator_cut_in_rad_s:
        Engine speed below which the alternator torque fades linearly to zero.
    """

    load_w: float = 0.0
    dcdc_efficiency: float = 0.93
    alternator_efficiency: float = 0.67
    alternator_cut_in_rad_s: float = 41.9  # 400 rpm


def hv_load_w(p: AccessoryParams, motor_present: bool) -> float:
    """Power (W) the 12 V load takes from the traction pack: ``P_load / eta_dcdc`` on the
    mild hybrid, 0 on the conventional car (its alternator carries the load)."""
    if not motor_present or p.load_w <= 0.0:
        return 0.0
    return p.load_w / p.dcdc_efficiency


def alternator_torque_nm(
    p: AccessoryParams, motor_present: bool, engine_speed_rad_s: float
) -> float:
    """Load torque (Nm, >= 0) of the alternator on the crank of the conventional car:
    ``P_load / (eta_alt max(omega_e, omega_cut))``, scaled by ``omega_e / omega_cut`` below
    the cut-in speed (zero at standstill and on the mild hybrid)."""
    if motor_present or p.load_w <= 0.0 or not engine_speed_rad_s > 0.0:
        return 0.0  # (NaN speed included, as the compiled kernel)
    w_cut = p.alternator_cut_in_rad_s
    p_shaft_w = p.load_w / p.alternator_efficiency  # (the compiled kernel's order of operations)
    if engine_speed_rad_s >= w_cut:
        return p_shaft_w / engine_speed_rad_s
    return p_shaft_w / w_cut * (engine_speed_rad_s / w_cut)
