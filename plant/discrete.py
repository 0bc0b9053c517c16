"""Exact discretisation of the linear driveline between events.

Between events (clutch lock/unlock, synchroniser lock, gear in/out) the driveline is linear.
With the external torques held constant over a step (zero-order hold) the step is exact:
``z(t + dt) = expm(F dt) z(t)`` with the augmented state ``z = [x; u]`` and
``F = [[A, Bu], [0, 0]]``. The stiff 300-470 Hz modes therefore cost nothing at a 1 ms step.

The state of one topology is ``x = [omega (n nodes), delta (s springs), theta_w]``:
node speeds, spring deflections ``delta_j = theta_b - r theta_a`` and the wheel angle (for the
distance travelled). In these coordinates the equations of motion (eq. 12) read::

    J omega' = -B^T (k * delta + c * (B omega)) - c_ground * omega + u
    delta'   = B omega
    theta_w' = omega_w

Besides the transition matrices, every step also yields the exact integrals needed for the
energy balance: ``int x dt`` (work of the held torques) and ``int omega^T C omega dt``
(damper dissipation, by Van Loan's method).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from plant.driveline import Topology

__all__ = ["Discretisation", "augmented_generator", "continuous_matrices", "discretise"]

Array = NDArray[np.float64]


def continuous_matrices(topo: Topology) -> tuple[Array, Array, Array]:
    """Continuous-time ``A`` (N x N), ``Bu`` (N x n) and the damping matrix ``C`` (n x n).

    ``N = n + s + 1``; ``C`` is the global damping matrix so that the damper dissipation rate
    is ``omega^T C omega``.
    """
    n, s = topo.n_nodes, topo.n_springs
    b = topo.incidence
    k = np.array([sp.stiffness_nm_rad for sp in topo.springs])
    jinv = 1.0 / topo.inertia_kg_m2
    c_glob = topo.damping_nms_rad
    big_n = n + s + 1
    a = np.zeros((big_n, big_n))
    a[:n, :n] = -jinv[:, None] * c_glob
    a[:n, n : n + s] = -jinv[:, None] * (b.T * k[None, :])
    a[n : n + s, :n] = b
    a[n + s, topo.index("w")] = 1.0
    bu = np.zeros((big_n, n))
    bu[:n, :n] = np.diag(jinv)
    return a, bu, c_glob


@dataclass(frozen=True)
class Discretisation:
    """Exact ZOH step of one topology for one ``dt``.

    Attributes
    ----------
    step_matrix:
        ``[Ad | Bd]`` (N x (N + n)): ``x1 = step_matrix @ [x0; u]``.
    integral_matrix:
        ``[int Ad | int Bd]`` over the step: ``int_0^dt x dt = integral_matrix @ [x0; u]``.
    dissipation_matrix:
        Symmetric ``M`` with ``int omega^T C omega dt = z0^T M z0`` (Van Loan).
    """

    topology: Topology
    dt_s: float
    step_matrix: Array
    integral_matrix: Array | None
    dissipation_matrix: Array | None


def augmented_generator(topo: Topology) -> Array:
    """``F = [[A, Bu], [0, 0]]``: generator of the state augmented with the held torques."""
    a, bu, _ = continuous_matrices(topo)
    big_n, n = bu.shape
    f = np.zeros((big_n + n, big_n + n))
    f[:big_n, :big_n] = a
    f[:big_n, big_n:] = bu
    return f


def discretise(topo: Topology, dt_s: float, *, with_energy: bool = True) -> Discretisation:
    """Exact zero-order-hold discretisation of ``topo`` over ``dt_s``."""
    _, bu, c_glob = continuous_matrices(topo)
    big_n, n = bu.shape
    m = big_n + n
    f = augmented_generator(topo)
    # expm([[F, I], [0, 0]] dt) = [[e^{F dt}, int_0^dt e^{F t} dt], [0, I]]
    g = np.zeros((2 * m, 2 * m))
    g[:m, :m] = f
    g[:m, m:] = np.eye(m)
    eg = scipy.linalg.expm(g * dt_s)
    phi = eg[:m, :m]
    phi_int = eg[:m, m:]
    diss = None
    if with_energy:
        q = np.zeros((m, m))
        q[:n, :n] = c_glob
        vl = np.zeros((2 * m, 2 * m))
        vl[:m, :m] = -f.T
        vl[:m, m:] = q
        vl[m:, m:] = f
        ev = scipy.linalg.expm(vl * dt_s)
        diss = ev[m:, m:].T @ ev[:m, m:]
        diss = 0.5 * (diss + diss.T)
    return Discretisation(
        topology=topo,
        dt_s=dt_s,
        step_matrix=np.ascontiguousarray(phi[:big_n, :]),
        integral_matrix=np.ascontiguousarray(phi_int[:big_n, :]),
        dissipation_matrix=diss,
    )
