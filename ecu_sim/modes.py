"""Mode transitions of the motor controller: one function, driven by named conditions.

Priority, highest first: a safe state is left only by recovery (SAFE -> STANDBY after
``recovery_valid_steps`` fault-free steps) and the safe ramp only by reaching zero torque
(SAFE_RAMP -> SAFE); any fault sends every other mode to SAFE_RAMP (straight to SAFE when the
torque is already zero); then motor enable (OFF), torque fill, regeneration, boost, damping,
standby.
"""

from __future__ import annotations

from dataclasses import dataclass

from ecu_sim.signals import Mode

__all__ = ["FUNCTIONAL_MODES", "SAFE_MODES", "ModeConditions", "next_mode"]

#: Modes of the safe reaction.
SAFE_MODES: frozenset[Mode] = frozenset({Mode.SAFE_RAMP, Mode.SAFE})
#: Modes in which the motor produces torque on purpose (and active damping may run).
FUNCTIONAL_MODES: frozenset[Mode] = frozenset(
    {Mode.TORQUE_FILL, Mode.DAMPING, Mode.REGEN, Mode.BOOST}
)


@dataclass(frozen=True)
class ModeConditions:
    """Conditions evaluated in one step, the only inputs of ``next_mode``.

    Attributes
    ----------
    fault:
        A fault was detected in this step.
    ramp_complete:
        The safe ramp reaches zero torque in this step (or its time bound has passed).
    recovered:
        ``recovery_valid_steps`` consecutive fault-free steps have been seen.
    motor_enable:
        The VCU enables the motor and the inverter is usable.
    fill, regen, boost, damping:
        The function requests (each already includes its own enable switch and preconditions).
    """

    fault: bool = False
    ramp_complete: bool = False
    recovered: bool = False
    motor_enable: bool = True
    fill: bool = False
    regen: bool = False
    boost: bool = False
    damping: bool = False


def next_mode(mode: Mode, c: ModeConditions) -> Mode:
    """Mode after this step, from the previous mode and this step's conditions.

    Parameters
    ----------
    mode:
        Mode of the previous step.
    c:
        This step's conditions.

    Returns
    -------
    Mode
        The new mode.
    """
    if mode == Mode.SAFE:
        return Mode.STANDBY if c.recovered and not c.fault else Mode.SAFE
    if mode == Mode.SAFE_RAMP:
        return Mode.SAFE if c.ramp_complete else Mode.SAFE_RAMP
    if c.fault:
        return Mode.SAFE if c.ramp_complete else Mode.SAFE_RAMP
    if not c.motor_enable:
        return Mode.OFF
    if c.fill:
        return Mode.TORQUE_FILL
    if c.regen:
        return Mode.REGEN
    if c.boost:
        return Mode.BOOST
    if c.damping:
        return Mode.DAMPING
    return Mode.STANDBY
