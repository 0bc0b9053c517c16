"""Free vibration of the driveline (paper eqs. 12-13).

``J theta'' + C theta' + K theta = 0`` in state-space form ``x' = A x`` with
``A = [[0, I], [-J^-1 K, -J^-1 C]]``. For each eigenvalue ``lambda`` the paper tabulates the
natural frequency ``|lambda| / 2 pi`` (not ``Im lambda``) and the damping ratio
``-Re(lambda) / |lambda|``. Mode shapes come from the undamped problem ``K phi = w^2 J phi``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from plant.driveline import DrivelineParams, Topology, build_topology

__all__ = ["Mode", "modes", "modes_for", "state_matrix"]

_ZERO_TOL = 1e-6


@dataclass(frozen=True)
class Mode:
    """One mode: natural frequency, damping ratio and (undamped) mode shape."""

    natural_frequency_hz: float
    damping_ratio: float
    shape: NDArray[np.float64]
    nodes: tuple[str, ...]

    @property
    def damping_ratio_percent(self) -> float:
        return 100.0 * self.damping_ratio

    @property
    def rigid(self) -> bool:
        return self.natural_frequency_hz == 0.0

    @property
    def oscillating(self) -> bool:
        """Neither rigid nor overdamped (a complex eigenvalue pair)."""
        return not self.rigid and self.damping_ratio < 1.0


def state_matrix(topo: Topology) -> NDArray[np.float64]:
    """``A = [[0, I], [-J^-1 K, -J^-1 C]]`` (eq. 13) in the angle/speed coordinates."""
    n = topo.n_nodes
    jinv = np.diag(1.0 / topo.inertia_kg_m2)
    return np.block(
        [
            [np.zeros((n, n)), np.eye(n)],
            [-jinv @ topo.stiffness_nm_rad, -jinv @ topo.damping_nms_rad],
        ]
    )


def modes(topo: Topology) -> list[Mode]:
    """Modes of one topology: oscillating modes, highest frequency first, then overdamped
    ones, rigid-body modes (f = 0) last.

    Underdamped modes come from the complex-conjugate eigenvalue pairs of ``A``; each pair of
    zero eigenvalues is one rigid-body mode. Overdamped real eigenvalues (none for the paper's
    car; one for a car with a tyre slip damper, the wheel slipping against the car) are
    reported one by one with damping ratio 1, after the oscillating modes so that those keep
    their places beside the paper's tables.
    """
    lam = scipy.linalg.eigvals(state_matrix(topo))
    mag = np.abs(lam)
    scale = max(float(mag.max()), 1.0)
    zero = mag < _ZERO_TOL * scale
    n_rigid = int(np.count_nonzero(zero)) // 2
    osc = lam[(~zero) & (lam.imag > 0)]
    real = lam[(~zero) & (np.abs(lam.imag) <= 0)]
    # oscillating modes first (highest frequency first), then the overdamped ones
    order_o = np.argsort(-np.abs(osc))
    order_r = np.argsort(-np.abs(real))
    freqs = np.concatenate([np.abs(osc)[order_o], np.abs(real)[order_r]]) / (2 * np.pi)
    zetas = np.concatenate(
        [(-osc.real / np.abs(osc))[order_o], (-real.real / np.abs(real))[order_r]]
    )

    w2, phi = scipy.linalg.eigh(topo.stiffness_nm_rad, np.diag(topo.inertia_kg_m2))
    order_u = np.argsort(-w2)
    shapes = [phi[:, k] / np.max(np.abs(phi[:, k])) for k in order_u]
    out = [
        Mode(
            float(f), float(z), shapes[k] if k < len(shapes) else np.zeros(topo.n_nodes), topo.nodes
        )
        for k, (f, z) in enumerate(zip(freqs, zetas))
    ]
    for k in range(n_rigid):
        rigid_shape = (
            shapes[len(freqs) + k] if len(freqs) + k < len(shapes) else np.ones(topo.n_nodes)
        )
        out.append(Mode(0.0, 0.0, rigid_shape, topo.nodes))
    return out


def modes_for(p: DrivelineParams, *, gear: int, clutch_locked: bool = True) -> list[Mode]:
    """Modes with gear ``gear`` engaged (eqs. 12-13)."""
    return modes(build_topology(p, clutch_locked=clutch_locked, gear=gear))
