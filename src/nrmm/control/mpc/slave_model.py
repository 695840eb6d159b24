"""Process model of the slave MPC (eq. 4.7-4.10), its incremental form (eq. 4.35-4.36), the
prediction matrices (eq. 4.40-4.43) and the DARE terminal weight (eq. 4.39).

Symbols (the dissertation's, section 4.3.2 and 4.3.4):

* ``x_d = [ω, T_ice, T_isg]``, ``u = [T_ice,set, T_isg,set]``, ``z = T_load = P_load/ω``,
  ``y = ω`` (eq. 4.7);
* discrete model ``x_d(k+1) = A x_d(k) + B u(k) + E z(k)``, ``ω = C x_d`` (eq. 4.8-4.9);
* augmented state ``x_s = [Δx_d; y]`` with ``A_s, B_s, C_s, E_s`` (eq. 4.35-4.36), driven by
  ``Δu`` and ``Δz``.

.. math::
    A = \\begin{bmatrix} 1 & t_s/\\Theta & t_s/\\Theta \\\\ 0 & a_{ice} & 0 \\\\
        0 & 0 & a_{isg}\\end{bmatrix},\\quad
    B = \\begin{bmatrix} 0 & 0 \\\\ 1-a_{ice} & 0 \\\\ 0 & 1-a_{isg}\\end{bmatrix},\\quad
    E = \\begin{bmatrix} -t_s/\\Theta \\\\ 0 \\\\ 0 \\end{bmatrix}

with ``a = τ/(τ + t_s)`` as eq. 4.10 writes it (backward-Euler lag; ``lag="zoh"`` gives the
exact ``a = exp(−t_s/τ)`` the plant uses). **E has a minus sign**: eq. 4.10 prints
``E = [t_s/Θ 0 0]ᵀ``, which with ``+ E T_load`` contradicts eq. 4.4 (docs/conventions.md, signs).

Prediction (eq. 4.40): ``Ŷ = [ω(k+1) … ω(k+n_p−1), x_s(k+n_p)ᵀ]ᵀ = F x_s + Φ_u ΔU + Φ_z ΔZ``
with ``ΔU = [Δu(k) … Δu(k+n_c−1)]`` (the indices of eq. 4.38/4.42; eq. 4.37 counts from k+1)
and ``ΔZ = [Δz(k) … Δz(k+n_p−1)]``; moves after ``n_c`` are zero (input held).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_are

__all__ = ["SlaveModel", "augment", "dare_terminal_weight", "prediction_matrices", "slave_model"]

_LAGS = ("eq4.10", "zoh")


@dataclass(frozen=True)
class SlaveModel:
    """The discrete slave model (eq. 4.8-4.10) and its incremental form (eq. 4.35-4.36).

    Attributes
    ----------
    A, B, C, E : ndarray
        ``(3, 3), (3, 2), (1, 3), (3, 1)``: eq. 4.10 (E with the corrected sign).
    A_s, B_s, C_s, E_s : ndarray
        ``(4, 4), (4, 2), (1, 4), (4, 1)``: eq. 4.35-4.36.
    dt_s : float
        Sampling time t_s,s.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    E: np.ndarray
    A_s: np.ndarray
    B_s: np.ndarray
    C_s: np.ndarray
    E_s: np.ndarray
    dt_s: float


def _lag_pole(tau_s: float, dt_s: float, lag: str) -> float:
    if lag == "eq4.10":
        return tau_s / (tau_s + dt_s)  # eq. 4.10: τ/(τ + t_s)
    return math.exp(-dt_s / tau_s)


def slave_model(
    dt_s: float,
    inertia_kg_m2: float,
    tau_ice_s: float,
    tau_isg_s: float,
    lag: str = "eq4.10",
) -> SlaveModel:
    """Build eq. 4.8-4.10 and the augmented eq. 4.35-4.36.

    Parameters
    ----------
    dt_s : float
        t_s,s (0.01 s in Table 5.1).
    inertia_kg_m2, tau_ice_s, tau_isg_s : float
        Θ, τ_ice, τ_isg.
    lag : {"eq4.10", "zoh"}
        Discretisation of the torque lags: eq. 4.10's ``τ/(τ+t_s)`` or the exact ``exp(−t_s/τ)``.
    """
    for name, value in (
        ("dt_s", dt_s),
        ("inertia_kg_m2", inertia_kg_m2),
        ("tau_ice_s", tau_ice_s),
        ("tau_isg_s", tau_isg_s),
    ):
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
    if lag not in _LAGS:
        raise ValueError(f"lag: expected one of {list(_LAGS)}, got {lag!r}")
    a_ice = _lag_pole(tau_ice_s, dt_s, lag)
    a_isg = _lag_pole(tau_isg_s, dt_s, lag)
    k = dt_s / inertia_kg_m2
    A = np.array([[1.0, k, k], [0.0, a_ice, 0.0], [0.0, 0.0, a_isg]])  # eq. 4.10
    B = np.array([[0.0, 0.0], [1.0 - a_ice, 0.0], [0.0, 1.0 - a_isg]])  # eq. 4.10
    C = np.array([[1.0, 0.0, 0.0]])  # eq. 4.9
    E = np.array([[-k], [0.0], [0.0]])  # eq. 4.10 with the sign of eq. 4.4 (docs/conventions.md)
    A_s, B_s, C_s, E_s = augment(A, B, C, E)
    return SlaveModel(A, B, C, E, A_s, B_s, C_s, E_s, float(dt_s))


def augment(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, E: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Incremental augmented model with an embedded integrator (eq. 4.35-4.36)."""
    n = B.shape[0]
    p = C.shape[0]
    if A.shape != (n, n) or C.shape[1] != n or E.shape[0] != n:
        raise ValueError(
            f"augment: expected A (n, n), B (n, m), C (p, n), E (n, q), got A {A.shape}, "
            f"B {B.shape}, C {C.shape}, E {E.shape}"
        )
    A_s = np.block([[A, np.zeros((n, p))], [C @ A, np.eye(p)]])  # eq. 4.35
    B_s = np.vstack([B, C @ B])  # eq. 4.35
    E_s = np.vstack([E, C @ E])  # eq. 4.35
    C_s = np.hstack([np.zeros((p, n)), np.eye(p)])  # eq. 4.36
    return A_s, B_s, C_s, E_s


def prediction_matrices(
    A_s: np.ndarray,
    B_s: np.ndarray,
    C_s: np.ndarray,
    E_s: np.ndarray,
    n_p: int,
    n_c: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``F_s, Φ_s,u, Φ_s,z`` of eq. 4.41-4.43 for ``Ŷ`` of eq. 4.40.

    Rows: ``n_p − 1`` outputs ω(k+1..k+n_p−1), then the ``n_x`` entries of x_s(k+n_p).
    ``Φ_u`` has ``n_c`` block columns (Δu(k+j), zero after n_c), ``Φ_z`` has ``n_p``.
    """
    if not (isinstance(n_p, int) and isinstance(n_c, int) and 1 <= n_c <= n_p and n_p >= 2):
        raise ValueError(
            f"n_p, n_c: expected integers with 1 <= n_c <= n_p, n_p >= 2, "
            f"got n_p={n_p!r}, n_c={n_c!r}"
        )
    n_x, n_u = B_s.shape
    n_z = E_s.shape[1]
    powers = [np.eye(n_x)]
    for _ in range(n_p):
        powers.append(A_s @ powers[-1])
    n_rows = (n_p - 1) + n_x
    F = np.vstack([C_s @ powers[i] for i in range(1, n_p)] + [powers[n_p]])  # eq. 4.41
    Phi_u = np.zeros((n_rows, n_c * n_u))
    Phi_z = np.zeros((n_rows, n_p * n_z))
    for i in range(1, n_p + 1):  # prediction step k+i
        rows = slice(i - 1, i) if i < n_p else slice(n_p - 1, n_rows)
        out = C_s if i < n_p else np.eye(n_x)
        for j in range(i):  # input/disturbance at k+j acts on x(k+i) through A^(i-1-j)
            gain = out @ powers[i - 1 - j]
            if j < n_c:
                Phi_u[rows, j * n_u : (j + 1) * n_u] = gain @ B_s  # eq. 4.42
            Phi_z[rows, j * n_z : (j + 1) * n_z] = gain @ E_s  # eq. 4.43
    return F, Phi_u, Phi_z


def dare_terminal_weight(
    A_s: np.ndarray, B_s: np.ndarray, C_s: np.ndarray, Q_s: float, R_s: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Terminal weight ``P_s`` and LQR gain ``K_s`` of eq. 4.39.

    ``P = AᵀPA − Kᵀ(R + BᵀPB)K + CᵀQC``, ``K = (R + BᵀPB)⁻¹BᵀPA``.
    """
    R = np.atleast_2d(np.asarray(R_s, float))
    Q = C_s.T @ (float(Q_s) * C_s)
    P = solve_discrete_are(A_s, B_s, Q, R)  # eq. 4.39
    P = 0.5 * (P + P.T)
    K = np.linalg.solve(R + B_s.T @ P @ B_s, B_s.T @ P @ A_s)  # eq. 4.39
    return P, K
