"""SoC model of the master MPC (eq. 4.11-4.23), its inner relaxation loop, the time-varying
prediction matrices (eq. 4.52-4.56) and the terminal weight (eq. 4.51).

Symbols (section 4.3.2 and 4.3.5): input ``u = T_ice,dmd``, disturbance ``z = T_load =
P_load/ω_dmd``, state and output ``SoC`` (eq. 4.20), ISG torque ``T_isg = z − u`` (eq. 4.13).
Over the prediction step ``l`` of length ``t_l`` (non-equidistant, eq. 4.18 adapted):

.. math::
    \\mathrm{SoC}(l+1) = \\mathrm{SoC}(l) + k_{batt}(l)\\, I(l), \\qquad
    k_{batt}(l) = \\eta(l)\\, t_l / Q_{c,batt} \\quad (4.18, 4.19)

    I(l) \\approx I^0(l) + k_I(l) (T_{isg}(l) - T^0_{isg}(l)) \\quad (4.12, 4.15)

with ``k_I`` the slope of the fitted current surface (eq. 4.14-4.16, :class:`CurrentSurfaceFit`)
at the linearisation trajectory ``(ω^0, T^0_isg, V^0)``. This is eq. 4.21-4.23 with
``B(l) = −k_I k_batt``, ``E(l) = k_I k_batt``, plus the affine term ``k_batt (I^0 − k_I T^0_isg)``
that makes the model exact on the linearisation trajectory (the dissertation's ``I = k_I T`` drops
it; its proportional form would blow up near ``T_isg = 0``, where the no-load current is not 0).

Written in increments ``u(l) = u(k−1) + Σ_{j≤l} Δu(j)`` (likewise z), the SoC at ``k+i`` has the
coefficients ``−Σ_{l=j}^{i−1} b(l)`` on ``Δu(j)`` and ``+Σ_{l=j}^{i−1} b(l)`` on ``Δz(j)``,
``b = k_I k_batt``: the *sums* of eq. 4.55-4.56 that replace the powers of A_m because the model is
time-varying.

**Inner loop** (relaxation over the voltage): from ``V^0 = V(k)``, iterate
``I = I_fit(ω, T_isg, V) + δI``, SoC by eq. 4.11/4.19, ``V = V_0(SoC) + R(SoC) I`` (eq. 4.17, the
pack's V_0 and R tabulated over SoC at the measured temperature) until ``max|ΔV| < δ`` or the
iteration budget. ``δI`` is the filtered offset between the measured and the fitted current (the
role of the measured ΔSoC in the augmented state x_m = [ΔSoC, SoC], eq. 4.48), so a model
error does not bias the SoC prediction.
"""

from __future__ import annotations

import functools
import math
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numba import njit

from nrmm.control.mpc.slave_model import dare_terminal_weight
from nrmm.powertrain.pack import PackState

if TYPE_CHECKING:
    from nrmm.control.base import Pack

__all__ = [
    "BatteryTable",
    "MasterLinearization",
    "battery_table",
    "free_response",
    "linearize",
    "master_prediction_matrices",
    "master_terminal_weight",
    "prediction_steps",
    "simulate_soc",
]

SOC_PERCENT = 100.0  # the cost and the slack measure SoC in % (assumption, see master_mpc)


def prediction_steps(dt_master_s: float, n_p: int, horizon_s: float) -> np.ndarray:
    """Step lengths ``t_l`` (s) of the ``n_p`` prediction instants (eq. 4.18 adapted).

    The first step is ``t_s,m``; the lengths grow geometrically so that they sum to
    ``horizon_s`` (equidistant when ``horizon_s <= n_p t_s,m``).
    """
    if not (isinstance(n_p, int) and n_p >= 2):
        raise ValueError(f"n_p: expected an integer >= 2, got {n_p!r}")
    if not (dt_master_s > 0 and math.isfinite(horizon_s) and horizon_s > 0):
        raise ValueError(
            f"dt_master_s, horizon_s: expected positive numbers, got {dt_master_s!r}, {horizon_s!r}"
        )
    if horizon_s <= n_p * dt_master_s * (1.0 + 1e-12):
        return np.full(n_p, dt_master_s)
    target = horizon_s / dt_master_s
    lo, hi = 1.0, 2.0
    while (hi**n_p - 1.0) / (hi - 1.0) < target:
        hi *= 2.0
    for _ in range(100):  # bisection on the ratio r: Σ r^l = target
        mid = 0.5 * (lo + hi)
        if (mid**n_p - 1.0) / (mid - 1.0) < target:
            lo = mid
        else:
            hi = mid
    steps = dt_master_s * (0.5 * (lo + hi)) ** np.arange(n_p)
    return steps * (horizon_s / steps.sum())


class BatteryTable(NamedTuple):
    """V_0(SoC) and R(SoC) of eq. 4.17 at one temperature, tabulated from the pack model."""

    soc: np.ndarray
    ocv_V: np.ndarray
    resistance_ohm: np.ndarray

    def voltage_V(self, soc: np.ndarray, current_A: np.ndarray) -> np.ndarray:
        """``V = V_0(SoC) + R(SoC) I`` (eq. 4.17, current positive when charging)."""
        v0 = np.interp(soc, self.soc, self.ocv_V)
        return v0 + np.interp(soc, self.soc, self.resistance_ohm) * current_A  # eq. 4.17


def battery_table(pack: Pack, temperature_degC: float, n_points: int = 21) -> BatteryTable:
    """Tabulate the pack's V_0 and R = dV/dI over SoC 0..1 at ``temperature_degC``."""
    soc = np.linspace(0.0, 1.0, n_points)
    tables = getattr(pack, "tables_at_temperature", None)
    if tables is not None:  # the pack's own vectorised evaluation
        ocv, r = tables(soc, float(temperature_degC))
        return BatteryTable(soc, ocv, np.maximum(r, 1e-9))
    ocv = np.empty(n_points)
    r = np.empty(n_points)
    for i, s in enumerate(soc):
        state = PackState(float(s), float(temperature_degC))
        ocv[i] = pack.open_circuit_voltage_V(state)
        r[i] = pack.voltage_V(state, 1.0) - ocv[i]
    return BatteryTable(soc, ocv, np.maximum(r, 1e-9))


class MasterLinearization(NamedTuple):
    """The converged inner loop over the horizon (arrays of length n_p)."""

    speed_rad_s: np.ndarray
    torque_isg_Nm: np.ndarray  # T^0_isg
    current_A: np.ndarray  # I^0 (incl. the offset δI)
    voltage_V: np.ndarray  # V^0
    soc: np.ndarray  # SoC(k+1..k+n_p) on the linearisation trajectory
    k_I: np.ndarray  # A/(N·m), eq. 4.15-4.16
    k_batt: np.ndarray  # 1/(A), eq. 4.18
    iterations: int
    converged: bool
    max_delta_V: float
    step_norms_V: tuple[float, ...] = ()  # ‖V_j − V_{j−1}‖₂ per pass (Fig. 4.6's contraction)


def _coulomb(current_A: np.ndarray, steps_s: np.ndarray, capacity_As: float, eta: tuple) -> tuple:
    eta_l = np.where(current_A > 0, eta[0], eta[1])  # eq. 4.19
    k_batt = eta_l * steps_s / capacity_As  # eq. 4.18
    return k_batt, eta_l


def linearize(
    fit: Any,
    table: BatteryTable,
    capacity_Ah: float,
    efficiencies: tuple[float, float],
    soc0: float,
    voltage0_V: float,
    speed_rad_s: np.ndarray,
    torque_isg_Nm: np.ndarray,
    steps_s: np.ndarray,
    current_offset_A: float = 0.0,
    tolerance_V: float = 0.1,
    max_iterations: int = 10,
) -> MasterLinearization:
    """Inner iteration loop: the voltage trajectory by relaxation (section 4.3.5).

    ``efficiencies = (η_cha, η_dis)`` of eq. 4.19. The SoC used for V(l) is the SoC at the
    start of step l.
    """
    q_As = capacity_Ah * 3600.0
    v = np.full(steps_s.shape, float(voltage0_V))  # V_init: the actual voltage
    w, t = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(torque_isg_Nm, float))
    per_level = fit.level_currents_A(w, t)  # eq. 4.14 at each level; only V changes below
    norms = np.empty(max(int(max_iterations), 0))
    iterations, converged, dv = _relax(
        v, np.ascontiguousarray(per_level, float), np.asarray(fit.voltages_V, float),
        float(current_offset_A), np.asarray(steps_s, float), q_As, float(efficiencies[0]),
        float(efficiencies[1]), float(soc0), table.soc, table.ocv_V, table.resistance_ohm,
        float(tolerance_V), int(max_iterations), norms,
    )  # fmt: skip
    current = fit.between_levels_A(per_level, v) + current_offset_A
    k_batt, _ = _coulomb(current, steps_s, q_As, efficiencies)
    k_I = fit.k_I(speed_rad_s, torque_isg_Nm, v)  # eq. 4.15-4.16
    soc = soc0 + np.cumsum(k_batt * current)
    return MasterLinearization(
        np.asarray(speed_rad_s, float), np.asarray(torque_isg_Nm, float), current, v, soc,
        k_I, k_batt, iterations, converged, dv, tuple(norms[:iterations].tolist()),
    )  # fmt: skip


# The relaxation of :func:`linearize` runs up to ``max_iterations`` times over the N_p = 100
# instants at every outer iteration of every master step; in numpy each pass is some fifteen
# calls on 100-element arrays, mostly call overhead. Compiled, with the same operations in the
# same order as the array form (np.searchsorted/np.interp/np.cumsum semantics, written out).
@njit(cache=True)
def _relax(
    v: np.ndarray,
    per_level: np.ndarray,
    levels_V: np.ndarray,
    offset_A: float,
    steps_s: np.ndarray,
    q_As: float,
    eta_charge: float,
    eta_discharge: float,
    soc0: float,
    table_soc: np.ndarray,
    table_ocv_V: np.ndarray,
    table_r_ohm: np.ndarray,
    tolerance_V: float,
    max_iterations: int,
    norms: np.ndarray,
) -> tuple[int, bool, float]:  # pragma: no cover - compiled
    """The voltage relaxation in place on ``v``: ``(iterations, converged, max |ΔV|)``; the
    2-norm of each pass's change into ``norms``.

    Per pass: ``I = I_fit(V) + δI`` between the voltage levels (eq. 4.14, 4.16), the SoC by
    coulomb counting from ``soc0`` (eq. 4.11, 4.19), ``V = V_0(SoC) + R(SoC) I`` at the SoC at
    the start of each step, clipped to 0..1 (eq. 4.17).
    """
    n = v.shape[0]
    v_new = np.empty(n)
    iterations, converged, dv = 0, False, math.inf
    for it in range(1, max_iterations + 1):
        iterations = it
        soc_start, cumulative = soc0, 0.0
        dv, squares = 0.0, 0.0
        for step in range(n):
            current = _between_levels(per_level, step, levels_V, v[step]) + offset_A
            eta = eta_charge if current > 0 else eta_discharge
            k_batt = eta * steps_s[step] / q_As  # eq. 4.18
            s = min(max(soc_start, 0.0), 1.0)
            v_new[step] = (
                _interp(s, table_soc, table_ocv_V) + _interp(s, table_soc, table_r_ohm) * current
            )  # eq. 4.17
            cumulative += k_batt * current
            soc_start = soc0 + cumulative  # eq. 4.11, 4.21: SoC at the start of the next step
            change = abs(v_new[step] - v[step])
            squares += change * change
            if change > dv or change != change:  # np.max: NaN propagates
                dv = change
        norms[it - 1] = math.sqrt(squares)
        v[:] = v_new
        if dv < tolerance_V:
            converged = True
            break
    return iterations, converged, dv


@njit(cache=True)
def _between_levels(
    per_level: np.ndarray, row: int, levels_V: np.ndarray, voltage_V: float
) -> float:  # pragma: no cover - compiled
    """:meth:`CurrentSurfaceFit.between_levels_A` at one row (linear in V, extrapolating)."""
    n_levels = levels_V.shape[0]
    if n_levels == 1:
        return per_level[row, 0]
    i = -1
    for level in levels_V:  # np.searchsorted(levels, V, side="right") - 1
        if level <= voltage_V:
            i += 1
    i = min(max(i, 0), n_levels - 2)
    s = (voltage_V - levels_V[i]) / (levels_V[i + 1] - levels_V[i])
    lower, upper = per_level[row, i], per_level[row, i + 1]
    return lower + s * (upper - lower)


@njit(cache=True)
def _interp(x: float, xp: np.ndarray, fp: np.ndarray) -> float:  # pragma: no cover - compiled
    """``np.interp`` at one point, its rules spelled out (edges held, exact at grid points)."""
    n = xp.shape[0]
    if x != x:
        return x
    if x < xp[0]:
        return fp[0]
    if x > xp[n - 1]:
        return fp[n - 1]
    lo, hi = 0, n - 1  # bisection: xp[j] <= x < xp[j + 1]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    j = lo
    if x == xp[n - 1]:
        return fp[n - 1]
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    out = slope * (x - xp[j]) + fp[j]
    if out != out:  # numpy's guard against a non-finite slope
        out = slope * (x - xp[j + 1]) + fp[j + 1]
        if out != out and fp[j] == fp[j + 1]:
            out = fp[j]
    return out


def master_prediction_matrices(b: np.ndarray, n_c: int) -> tuple[np.ndarray, np.ndarray]:
    """``Φ_m,u`` (n_p × n_c) and ``Φ_m,z`` (n_p × n_p) of eq. 4.55-4.56 for SoC(k+1..k+n_p).

    Entry (i, j) is ``∓Σ_{l=j}^{i−1} b(l)`` with ``b = k_I k_batt`` (``B_m = −b``, ``E_m = b``,
    eq. 4.23); moves after n_c are zero (input held).
    """
    n_p = b.shape[0]
    if not (isinstance(n_c, int) and 1 <= n_c <= n_p):
        raise ValueError(f"n_c: expected an integer 1 <= n_c <= {n_p}, got {n_c!r}")
    c = np.cumsum(b)
    c_before = c - b  # Σ_{l<j} b(l)
    Phi_z = np.zeros((n_p, n_p))  # eq. 4.56: Σ_{l=j}^{i-1} E_m(k|l), on and below the diagonal
    np.subtract(c[:, None], c_before[None, :], out=Phi_z, where=_on_and_below(n_p))
    return -Phi_z[:, :n_c], Phi_z  # eq. 4.55: B_m = −E_m


@functools.lru_cache(maxsize=4)
def _on_and_below(n: int) -> np.ndarray:
    """The mask of the lower triangle with the diagonal (read-only, shared)."""
    out = np.tri(n, dtype=bool)
    out.flags.writeable = False
    return out


def free_response(
    soc0: float, lin: MasterLinearization, load_torque_prev_Nm: float, torque_ice_prev_Nm: float
) -> np.ndarray:
    """SoC(k+1..k+n_p) with ΔU = ΔZ = 0: the affine part of eq. 4.52.

    ``f_i = SoC(k) + Σ_{l<i} k_batt (I^0 − k_I T^0_isg) + b (z(k−1) − u(k−1))``.
    """
    b = lin.k_I * lin.k_batt
    affine = lin.k_batt * (lin.current_A - lin.k_I * lin.torque_isg_Nm)
    return soc0 + np.cumsum(affine + b * (load_torque_prev_Nm - torque_ice_prev_Nm))


def simulate_soc(
    soc0: float,
    lin: MasterLinearization,
    torque_ice_Nm: np.ndarray,
    load_torque_Nm: np.ndarray,
) -> np.ndarray:
    """Direct time-varying simulation of the linearised model (eq. 4.21), absolute inputs."""
    t_isg = load_torque_Nm - torque_ice_Nm  # eq. 4.13
    current = lin.current_A + lin.k_I * (t_isg - lin.torque_isg_Nm)  # eq. 4.12, linearised
    return soc0 + np.cumsum(lin.k_batt * current)  # eq. 4.21


def master_terminal_weight(
    b_end: float, q_m: float, r_m: float, start_gain: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``P_m`` and ``K_m`` of eq. 4.51 for ``x_m = [ΔSoC, SoC]`` (in %) at the last b.

    ``A_m = [[1, 0], [1, 1]]``, ``B_m = −b [1, 1]ᵀ`` (the augmentation eq. 4.48 of
    ``A_d = 1``, ``B_d = −b``), ``C_m = [0, 1]``. Returns ``(P_m, K_m, A_m, B_m)``.

    ``start_gain``: a stabilising gain near the solution (the last master step's K_m, whose b
    differs a little). The DARE is then solved by Newton's method (Hewer's iteration, a few 2×2
    Lyapunov equations) instead of the general solver, which costs a millisecond; the solution is
    accepted only when its DARE residual is at rounding level, else the general solver runs.
    """
    A_m = np.array([[1.0, 0.0], [1.0, 1.0]])  # eq. 4.48
    B_m = -SOC_PERCENT * b_end * np.ones((2, 1))  # eq. 4.48, 4.23
    C_m = np.array([[0.0, 1.0]])  # eq. 4.49
    R = np.array([[r_m]])
    if start_gain is not None:
        solved = _dare_by_newton(A_m, B_m, q_m * (C_m.T @ C_m), R, start_gain)
        if solved is not None:
            return solved[0], solved[1], A_m, B_m
    P_m, K_m = dare_terminal_weight(A_m, B_m, C_m, q_m, R)  # eq. 4.51
    return P_m, K_m, A_m, B_m


def _dare_by_newton(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, K: np.ndarray, steps: int = 12
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(P, K)`` of ``P = AᵀPA − AᵀPB(R + BᵀPB)⁻¹BᵀPA + Q`` (2 states, 1 input) from the gain
    ``K`` by Hewer's iteration: ``P`` of the closed loop ``A − BK`` from its Lyapunov equation
    (3 unknowns), then the gain of that ``P``. In floats: at this size numpy's per-call cost is
    most of the work. None when ``K`` does not stabilise or the residual does not vanish."""
    (a11, a12), (a21, a22) = A.tolist()
    b1, b2 = B[:, 0].tolist()
    (q11, q12), (_, q22) = Q.tolist()
    r = float(R[0, 0])
    k1, k2 = K[0].tolist()
    p = (math.nan, math.nan, math.nan)
    for _ in range(steps):
        c11, c12, c21, c22 = a11 - b1 * k1, a12 - b1 * k2, a21 - b2 * k1, a22 - b2 * k2
        det, trace = c11 * c22 - c12 * c21, c11 + c22
        if not (abs(det) < 1.0 and abs(trace) < 1.0 + det):  # Jury: eigenvalues inside 1
            return None
        # P = A_clᵀ P A_cl + W, P = [[p1, p2], [p2, p3]]: (I − M) p = w
        m = np.array(
            [
                [1.0 - c11 * c11, -2.0 * c11 * c21, -c21 * c21],
                [-c11 * c12, 1.0 - c11 * c22 - c21 * c12, -c21 * c22],
                [-c12 * c12, -2.0 * c12 * c22, 1.0 - c22 * c22],
            ]
        )
        w = (q11 + r * k1 * k1, q12 + r * k1 * k2, q22 + r * k2 * k2)
        p_new = tuple(np.linalg.solve(m, w).tolist())
        s1, s2 = b1 * p_new[0] + b2 * p_new[1], b1 * p_new[1] + b2 * p_new[2]  # BᵀP
        g = r + s1 * b1 + s2 * b2
        k1, k2 = (s1 * a11 + s2 * a21) / g, (s1 * a12 + s2 * a22) / g
        done = max(abs(x - y) for x, y in zip(p_new, p, strict=True)) <= 1e-13 * max(
            abs(x) for x in p_new
        )
        p = p_new
        if done:
            break
    P = np.array([[p[0], p[1]], [p[1], p[2]]])
    K_out = np.array([[k1, k2]])
    residual = A.T @ P @ A - A.T @ P @ B @ K_out + Q - P
    if not np.max(np.abs(residual)) <= 1e-9 * np.max(np.abs(P)):
        return None
    return P, K_out
