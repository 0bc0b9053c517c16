"""Five-speed manual gearbox with synchronisers: the parameters the stepper needs.

The ratios and inertias are part of the driveline (:class:`plant.driveline.DrivelineParams`).
What is left here is the synchroniser (paper section 2.1: "standard synchronizers"): while a
gear is being engaged in neutral, the synchroniser cone acts as a friction clutch of limited
capacity between the gearbox input side and the output shaft until their speeds match at the
engaged ratio, and then locks.

Gear mesh losses are not modelled (efficiency 1): docs/model.md notes the paper's tables leave no
room for grounded damping, and exact efficiency 1 keeps the plant's energy balance exact.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["GearboxParams"]


@dataclass(frozen=True, slots=True)
class GearboxParams:
    """Synchroniser parameters.

    Attributes
    ----------
    synchroniser_capacity_nm:
        Cone friction torque of the synchroniser at the shift force, referred to the gearbox
        input shaft (Nm).
    synchroniser_lock_tolerance_rad_s:
        Relative speed (referred to the input shaft) below which the synchroniser is taken as
        matched and the gear as engaged.
    """

    synchroniser_capacity_nm: float
    synchroniser_lock_tolerance_rad_s: float
