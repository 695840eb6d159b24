"""Economic cost of the master MPC: fuel and the value of charge instead of SoC tracking.

The dissertation's master cost (eq. 4.50, ``cost="tracking"``) weighs the SoC deviation and the
ICE torque moves. It keeps the engine smooth and leaves every transient to the ISG, whose round
trip through ISG, inverter and battery loses about a fifth of the energy. The *economic* cost
(``cost="economic"``, an extension: the dissertation has none) prices what the plan burns and
what it takes from the battery, on the same decision ``ΔU_m`` (ICE torque moves at the planned
speeds ``ω_i``), the same constraints and the same SoC prediction:

.. math::
    J_e = \\sum_{i=0}^{N_p-1} t_i \\, \\dot m_f(\\omega_i, u_i)
        + \\lambda \\sum_{i=0}^{N_p-1} t_i \\, \\frac{V_{ref}}{V_i} \\, q(\\omega_i, z_i - u_i)
        + Q_T \\bigl(\\mathrm{SoC}(k+N_p) - \\mathrm{SoC}_{dmd}\\bigr)^2
        + Q_S \\sum_{i=1}^{N_p} t_i \\bigl(\\mathrm{SoC}(k+i) - \\mathrm{SoC}_{dmd}\\bigr)^2
        + R_e \\sum_{i=0}^{N_c-1} \\Delta u_i^2 + \\rho_2 \\varepsilon^2 + \\rho_1 \\varepsilon

* ``ṁ_f(ω, T) ≈ a_0(ω) + a_1(ω) T + a_2(ω) T²`` (g/s), ``a_2 >= 0``: a convex quadratic in the
  ICE torque, fitted at each speed of a grid to the engine's fuel map over ``0 <= T <=
  T_max(ω)`` (:func:`fuel_model`) and interpolated linearly over speed (a positive combination of
  convex functions stays convex);
* ``q(ω, T_isg) ≈ c_0(ω) + c_1(ω) T_isg + c_2(ω) T_isg²`` (unit SoC per s, positive when
  discharging), ``c_2 >= 0``: the charge the ISG draws, through its motor + inverter map, the
  pack's ``P = −(V_0 + R I) I`` at SoC_dmd and the initial temperature (the resistive loss) and
  the Coulomb efficiencies of eq. 4.19 (:func:`charge_model`), fitted over the ISG's torque range
  where the battery current stays within its limits. ``V_ref/V_i`` (the pack's open-circuit
  voltage at SoC_dmd over the predicted voltage) carries the fit to the planned voltage: the
  same power draws more current at a lower voltage;
* ``λ`` (g per unit SoC) is the marginal value of charge: what a unit of SoC is worth in fuel.
  The default 1175 g is the DP's (``docs/results/baselines.md``, the fuel saved per unit of
  terminal SoC); it is a tuning parameter, chosen on generated training cycles
  (``experiments/exp_economic.py``);
* ``Q_T`` (g per (% SoC)²) is a soft terminal term on the predicted SoC at the end of the horizon
  (the linearised SoC model of :mod:`nrmm.control.mpc.master_model`), so the plan is charge
  sustaining; ``Q_S`` (g per (% SoC)² and second) weighs the SoC deviation along the
  horizon. Without it the receding plan defers the recharge the terminal term asks for to the
  end of a horizon that is never reached, and the SoC settles 1-3 %-points below SoC_dmd over
  repeated cycles (on ten repetitions of generated training cycles, with a perfect forecast as
  with cycle detection; the tracking master, which weighs the deviation at every step, holds
  it); ``R_e`` (g per (N·m)²) is a small move weight that keeps the Hessian positive
  definite where the fits are flat.

The fits are convex by construction (a quadratic least-squares fit whose curvature comes out
negative is replaced by the straight-line fit, which is then the least-squares optimum under
``a_2 >= 0``), so the QP stays convex and DAQP solves it as the tracking one. The speed is not a
decision of the QP: it stays the operating-line speed of the planned power (the outer loop of
:mod:`nrmm.control.mpc.master`), because fuel over speed and torque is not jointly convex.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from nrmm.control.mpc.master_model import SOC_PERCENT
from nrmm.powertrain.pack import PackState

if TYPE_CHECKING:
    from nrmm.control.base import HybridPlant

__all__ = [
    "EconomicCostModel",
    "QuadraticOverSpeed",
    "charge_model",
    "economic_cost_terms",
    "fit_convex_quadratic",
    "fuel_model",
]

_FIT_POINTS = 81  # torque samples per speed of the grid


def fit_convex_quadratic(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares ``y ≈ c_0 + c_1 x + c_2 x²`` with ``c_2 >= 0``; returns (c, residuals).

    With one inequality on one coefficient the constrained optimum is either the unconstrained
    fit (``c_2 >= 0``) or the straight-line fit (``c_2 = 0``).
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    if x.shape != y.shape or x.size < 3:
        raise ValueError(f"fit: expected two arrays of equal length >= 3, got {x.shape}, {y.shape}")
    c2, c1, c0 = np.polyfit(x, y, 2)
    if c2 < 0.0:
        c1, c0 = np.polyfit(x, y, 1)
        c2 = 0.0
    c = np.array([c0, c1, c2])
    return c, y - (c0 + c1 * x + c2 * x * x)


@dataclass(frozen=True)
class QuadraticOverSpeed:
    """``y(ω, T) = c_0(ω) + c_1(ω) T + c_2(ω) T²``, coefficients linear in ω between grid speeds.

    Attributes
    ----------
    speed_rad_s : ndarray (n,)
        Grid speeds (rad/s), increasing.
    coefficients : ndarray (n, 3)
        ``c_0, c_1, c_2`` per grid speed, ``c_2 >= 0``.
    rms, max_abs : ndarray (n,)
        Fit scatter per grid speed (units of ``y``).
    """

    speed_rad_s: np.ndarray
    coefficients: np.ndarray
    rms: np.ndarray
    max_abs: np.ndarray

    def at(self, speed_rad_s: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(c_0, c_1, c_2)`` at the speeds ``speed_rad_s`` (held beyond the grid)."""
        w = np.asarray(speed_rad_s, float)
        c0, c1, c2 = self._columns
        xp = self.speed_rad_s
        return np.interp(w, xp, c0), np.interp(w, xp, c1), np.interp(w, xp, c2)

    @functools.cached_property
    def _columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The coefficient columns, contiguous (np.interp would copy a column every call)."""
        c = np.asarray(self.coefficients, float)
        return c[:, 0].copy(), c[:, 1].copy(), c[:, 2].copy()

    def __call__(self, speed_rad_s: Any, torque_Nm: Any) -> np.ndarray:
        c0, c1, c2 = self.at(speed_rad_s)
        t = np.asarray(torque_Nm, float)
        return c0 + c1 * t + c2 * t * t

    def scatter_at(self, speed_rad_s: Any) -> np.ndarray:
        """The largest fit residual (units of ``y``), interpolated over speed."""
        return np.interp(np.asarray(speed_rad_s, float), self.speed_rad_s, self.max_abs)


def _over_speed(speeds: np.ndarray, sample: Any) -> QuadraticOverSpeed:
    coefficients, rms, max_abs = [], [], []
    for w in speeds:
        x, y = sample(float(w))
        c, res = fit_convex_quadratic(x, y)
        coefficients.append(c)
        rms.append(float(np.sqrt(np.mean(res * res))))
        max_abs.append(float(np.max(np.abs(res))))
    return QuadraticOverSpeed(speeds, np.array(coefficients), np.array(rms), np.array(max_abs))


def fuel_model(engine: Any, speeds_rad_s: np.ndarray) -> QuadraticOverSpeed:
    """Convex quadratic fuel flow (g/s) in the ICE torque, ``0 <= T <= T_max(ω)``, per speed."""

    def sample(w: float) -> tuple[np.ndarray, np.ndarray]:
        t = np.linspace(0.0, float(engine.max_torque_Nm(w)), _FIT_POINTS)
        return t, np.asarray(engine.fuel_rate_g_s(w, t), float)

    return _over_speed(np.asarray(speeds_rad_s, float), sample)


def charge_model(
    isg: Any,
    pack: Any,
    battery: Any,
    speeds_rad_s: np.ndarray,
    soc: float,
    torque_fraction: float = 1.0,
) -> tuple[QuadraticOverSpeed, float]:
    """Convex quadratic charge drawn (unit SoC per s, + discharging) in the ISG torque, per speed.

    The battery current solves the ISG's DC power on the pack at ``soc`` and the pack's initial
    temperature (``battery.initial_degC``); only torques whose current stays inside
    ``[current_min_A, current_max_A]`` and ``|T| <= torque_fraction · T_isg,max(ω)`` enter the
    fit. Returns the model and the open-circuit voltage ``V_ref`` (V) it was fitted at.
    """
    state = PackState(float(soc), float(battery.initial_degC))
    v_ref = float(pack.open_circuit_voltage_V(state))
    q_As = battery.capacity_Ah * 3600.0

    def sample(w: float) -> tuple[np.ndarray, np.ndarray]:
        t_max = torque_fraction * float(isg.max_torque_Nm(w, v_ref))
        t = np.linspace(-t_max, t_max, _FIT_POINTS)
        power = np.asarray(isg.electrical_power_W(w, t), float)
        current = np.array([pack.current_for_power_A(state, float(p))[0] for p in power])
        eta = np.where(current > 0, battery.charge_efficiency, battery.discharge_efficiency)
        inside = (current >= battery.current_min_A) & (current <= battery.current_max_A)
        return t[inside], -eta[inside] * current[inside] / q_As  # eq. 4.11, 4.19

    return _over_speed(np.asarray(speeds_rad_s, float), sample), v_ref


@dataclass(frozen=True)
class EconomicCostModel:
    """The fuel and charge fits of the economic master cost, over the shaft's speed range."""

    fuel: QuadraticOverSpeed  # g/s over T_ice
    charge: QuadraticOverSpeed  # unit SoC/s over T_isg, + discharging
    reference_voltage_V: float  # V_ref: the open-circuit voltage the charge fit is at

    @classmethod
    def from_plant(
        cls, plant: HybridPlant, soc: float, torque_fraction: float = 1.0, n_speeds: int = 21
    ) -> EconomicCostModel:
        """Fit both models on ``n_speeds`` speeds of the shaft's range (the charge at ``soc``,
        over ``torque_fraction`` of the ISG's torque range, see :func:`charge_model`)."""
        if not (isinstance(n_speeds, int) and n_speeds >= 2):
            raise ValueError(f"economic cost: expected n_speeds >= 2, got {n_speeds!r}")
        s = plant.config.shaft
        speeds = np.linspace(s.speed_min_rad_s, s.speed_max_rad_s, n_speeds)
        battery = plant.config.battery
        charge, v_ref = charge_model(
            plant.isg, plant.pack_model, battery, speeds, soc, torque_fraction
        )
        return cls(fuel_model(plant.engine, speeds), charge, v_ref)


@functools.lru_cache(maxsize=4)
def _later_of(n: int) -> np.ndarray:
    """``max(j, k)`` for j, k < n (read-only, shared)."""
    index = np.arange(n)
    out = np.maximum.outer(index, index)
    out.flags.writeable = False
    return out


def economic_cost_terms(
    model: EconomicCostModel,
    params: Any,
    speed_rad_s: np.ndarray,
    voltage_V: np.ndarray,
    steps_s: np.ndarray,
    load_torque_Nm: np.ndarray,
    torque_ice_prev_Nm: float,
    free_soc: np.ndarray,
    Phi_u: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """``(H, q)`` of ``J_e = ½ ΔUᵀ H ΔU + qᵀ ΔU + const`` (module docstring), without the slack.

    ``u = u(k−1) + G ΔU`` with ``G`` the lower-triangular ones (moves after ``N_c`` held, so
    ``GᵀDG`` and ``Gᵀg`` are tail sums),
    ``T_isg = z − u`` (eq. 4.13), ``free_soc`` the SoC trajectory with ΔU = 0 and ``Phi_u`` its
    sensitivity (eq. 4.52-4.55). ``params`` supplies ``charge_value_g`` (λ, g per unit SoC),
    ``terminal_weight_g`` (Q_T, g per (% SoC)²), ``soc_weight_g`` (Q_S, g per (% SoC)² and s),
    ``move_weight_g`` (R_e, g per (N·m)²) and
    ``soc_target``.
    """
    n_c = Phi_u.shape[1]
    lam = params.charge_value_g
    _, a1, a2 = model.fuel.at(speed_rad_s)  # the constant terms do not move the optimum
    _, c1, c2 = model.charge.at(speed_rad_s)
    scale = lam * steps_s * model.reference_voltage_V / np.maximum(voltage_V, 1.0)
    t_isg0 = load_torque_Nm - torque_ice_prev_Nm  # ISG torque with ΔU = 0
    curvature = steps_s * a2 + scale * c2  # d²J/du² per step (g per (N·m)²), >= 0
    slope = steps_s * (a1 + 2.0 * a2 * torque_ice_prev_Nm) - scale * (c1 + 2.0 * c2 * t_isg0)
    tail_curvature = np.cumsum(curvature[::-1])[::-1][:n_c]  # (Gᵀ D G)_jk = Σ_{i>=max(j,k)} d_i
    phi = SOC_PERCENT * Phi_u[-1]
    end_error = SOC_PERCENT * (free_soc[-1] - params.soc_target)
    q_t = params.terminal_weight_g
    H = 2.0 * (tail_curvature[_later_of(n_c)] + q_t * np.outer(phi, phi))
    H.flat[:: n_c + 1] += 2.0 * params.move_weight_g
    q = np.cumsum(slope[::-1])[::-1][:n_c] + 2.0 * q_t * end_error * phi  # Gᵀ slope + terminal
    if params.soc_weight_g > 0.0:  # Q_S along the horizon
        w = params.soc_weight_g * steps_s
        sens = SOC_PERCENT * Phi_u
        weighted = sens.T * w
        H += 2.0 * weighted @ sens
        q += 2.0 * weighted @ (SOC_PERCENT * (free_soc - params.soc_target))
    return H, q
