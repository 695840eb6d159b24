"""The nonlinear master MPC of section 4.3.5 (eq. 4.48-4.59): outer loop, QP, fallback.

Every ``t_s,m = 0.25 s`` the master turns the SoC demand and the forecast load trajectory Z_CD
(:mod:`nrmm.control.forecast.base`) into the slave's demands ``ω_dmd`` and ``T_ice,dmd``:

1. **Initial ICE load** ``P_ice,dmd``: the previous plan shifted by t_s,m (warm start), or Z_CD
   on the first step (the dissertation initialises with Z_CD every time).
2. **Speed** ``ω_dmd = ω_OOL(P_ice,dmd)`` from the engine's optimal operating line
   (:class:`nrmm.control.strategies.rule.OperatingLine`), ``z = P_load/ω_dmd``,
   ``T^0_isg = z − P_ice,dmd/ω_dmd`` (eq. 4.13).
3. **Inner loop**: the voltage/k_I trajectory by relaxation (:func:`master_model.linearize`).
4. **QP** (eq. 4.57) over ``x = [ΔU_m; ε]``:

   .. math::
       J_m = Q_m \\sum_{i=1}^{N_p-1} w_i (\\mathrm{SoC}_{dmd} - \\mathrm{SoC}(k+i))^2
           + R_m \\sum_{i=0}^{N_c-1} \\Delta u_m^2 + \\tilde x_m(k+N_p)^T P_m \\tilde x_m(k+N_p)
           + \\rho_2 \\varepsilon^2 + \\rho_1 \\varepsilon \\qquad (4.50)

   ``w_i = t_{i-1}/t_{s,m}`` (the "multiplication factor for each single SS-model" of the
   non-equidistant instants), ``x̃_m = [ΔSoC·t_s,m/t_N, SoC − SoC_dmd]`` and SoC in % (an
   assumption: the dissertation does not state the units of Q_m = 0.1/10, R_m = 0.01; in
   percent and N·m, 1 % SoC held over the horizon (Σ w_i = 1000) costs as much at Q_m = 10 as
   one ICE move of 1000 N·m).
   Constraints (eq. 4.34, 4.57): rate ``ΔT_ice`` as bounds scaled by ``t_l``; the ICE window
   ``max(0, z − T̂_isg,max) ≤ T_ice,dmd ≤ min(T_ice,max(ω), z − T̂_isg,min)`` (eq. 4.25-4.26 with
   ``P_ice,min = 0``, ``P_ice,max`` inside T_ice,max), the ISG window from its map at the
   predicted voltage and the battery current/voltage limits through the linearised current
   (eq. 4.27-4.30); windows widened to what the rates can reach (always feasible, as the slave);
   soft SoC limits ``SoC_min ≤ SoC ≤ SoC_max`` with one slack ε (in %).
5. **Outer loop** (eq. 4.58-4.59): ``T_ice,dmd = T_ice(k) + Σ Δu*`` (with ``T_ice(k)`` taken
   as the measured ICE power over ``ω_dmd(k)``: the model is in torque at the demanded speed, and
   the measured torque at a drooped speed would overstate the engine's power),
   ``P_ice,dmd = ω_dmd T_ice,dmd`` clipped to ``[0, P_ice,max]``; repeat from 2 until
   ``max|ΔP_ice,dmd| < γ`` or the iteration budget (n_outer = 3, n_inner = 10 as section 5.1).
   The plan returned is the last iterate with the speeds its QP used, so that its torques meet
   that QP's constraints (recomputing ω_OOL of the final power would move them).

**Cost.** ``cost="tracking"`` is eq. 4.50 above. ``cost="economic"`` replaces it by fuel, the
value of the charge drawn and a soft terminal SoC term (:mod:`nrmm.control.mpc.master_economic`);
constraints, SoC model and loops stay. With it, ``T_ice(k)`` of eq. 4.58 is the previous plan's
ICE power now (over ``ω_dmd(k)``) rather than the measured one: the strategy then holds the
plan's *ISG* torque and lets the engine take the rest of the actual load
(:mod:`nrmm.control.strategies.cascaded_mpc`), so the measured engine power follows the load,
not the plan, and restarting the plan from it would make the plan's first step a ramp that the
ISG carries.

A failed solve (or a non-finite measurement) never raises: the previous plan shifted by one
master step is returned (or, without one, the forecast load on the operating line) and the
status says ``fallback``.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from nrmm.control.mpc.master_economic import EconomicCostModel, economic_cost_terms
from nrmm.control.mpc.master_model import (
    SOC_PERCENT,
    MasterLinearization,
    battery_table,
    free_response,
    linearize,
    master_prediction_matrices,
    master_terminal_weight,
    prediction_steps,
)
from nrmm.control.mpc.master_parameters import MASTER_COSTS, MasterMpcParameters
from nrmm.control.mpc.qp import QpResult, QpSolver, make_qp_solver
from nrmm.powertrain.current_fit import CurrentSurfaceFit
from nrmm.powertrain.maps import clip
from nrmm.powertrain.operating_line import OperatingLine
from nrmm.powertrain.parameters import PowertrainConfig

if TYPE_CHECKING:
    from nrmm.control.base import HybridPlant, Pack
    from nrmm.powertrain.engine import Engine
    from nrmm.powertrain.isg import Isg

__all__ = [
    "MASTER_COSTS",
    "MasterMeasurement",
    "MasterMpc",
    "MasterMpcParameters",
    "MasterPlan",
    "MasterStatus",
    "master_step",
]


class MasterMeasurement(NamedTuple):
    """What the master sees at its step k (instant values and means over the last t_s,m)."""

    soc: float
    voltage_V: float
    battery_degC: float
    speed_rad_s: float
    torque_ice_Nm: float
    load_power_W: float
    speed_min_rad_s: float  # ω̂_min now (eq. 4.24)
    mean_speed_rad_s: float
    mean_torque_isg_Nm: float
    mean_voltage_V: float
    mean_current_A: float


class MasterPlan(NamedTuple):
    """The master's trajectories over its prediction instants (length n_p)."""

    offsets_s: np.ndarray  # start of each step from now
    steps_s: np.ndarray
    speed_rad_s: np.ndarray  # ω_dmd
    torque_ice_Nm: np.ndarray  # T_ice,dmd
    power_ice_W: np.ndarray  # P_ice,dmd
    load_power_W: np.ndarray  # Z_CD
    soc: np.ndarray  # predicted SoC at the end of each step


class MasterStatus(NamedTuple):
    """Outcome of one master step."""

    status: str  # "solved", or "fallback (<reason>)"
    fallback: bool
    outer_iterations: int
    outer_converged: bool
    inner_iterations: int  # summed over the outer iterations
    inner_converged: bool
    delta_power_W: float  # last max |ΔP_ice,dmd|
    qp_iterations: int
    slack_percent: float
    # ‖X_k − X_{k−1}‖₂ of the ICE power plan per outer iteration (nrmm.control.mpc.contraction)
    outer_step_norms_W: tuple[float, ...] = ()
    # ‖V_j − V_{j−1}‖₂ of the voltage relaxation per pass, for each outer iteration
    inner_step_norms_V: tuple[tuple[float, ...], ...] = ()


@dataclass(frozen=True)
class MasterContext:
    """What is constant over a run: parameters, component models, operating line, grid."""

    params: MasterMpcParameters
    config: PowertrainConfig
    engine: Engine
    isg: Isg
    pack: Pack
    fit: Any
    line: OperatingLine
    steps_s: np.ndarray
    offsets_s: np.ndarray
    economic: EconomicCostModel | None = None  # the fits of the economic cost
    # the last terminal gain of the tracking cost: the warm start of the next DARE
    dare_memory: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def build(cls, params: MasterMpcParameters, plant: HybridPlant) -> MasterContext:
        """From a :class:`nrmm.powertrain.ParallelHybridPlant`."""
        c = plant.config
        s = c.shaft
        line = OperatingLine.from_engine(
            plant.engine,
            s.speed_min_rad_s,
            s.speed_max_rad_s,
            params.line_fuel_tolerance,
            params.ool_power_step_W,
        )
        b = c.battery
        fit = CurrentSurfaceFit(
            voltages_V=(
                b.voltage_min_V,
                0.5 * (b.voltage_min_V + b.voltage_max_V),
                b.voltage_max_V,
            ),
            speed_range_rad_s=(s.speed_min_rad_s, s.speed_max_rad_s),
        ).fit(plant.isg)
        steps = prediction_steps(params.dt_s, params.n_p, params.horizon_s)
        offsets = np.concatenate([[0.0], np.cumsum(steps)[:-1]])
        economic = (
            EconomicCostModel.from_plant(plant, params.soc_target, params.charge_fit_fraction)
            if params.cost == "economic"
            else None
        )
        return cls(
            params,
            c,
            plant.engine,
            plant.isg,
            plant.pack_model,
            fit,
            line,
            steps,
            offsets,
            economic,
        )


def forecast_means(forecaster: Any, offsets_s: np.ndarray, steps_s: np.ndarray, n: int) -> Any:
    """Z_CD per prediction step: the forecast averaged over ``n`` points inside the step."""
    frac = (np.arange(n) + 0.5) / n
    points = offsets_s[:, None] + steps_s[:, None] * frac[None, :]
    return np.asarray(forecaster.forecast(points.ravel()), float).reshape(points.shape).mean(1)


def _speed(ctx: MasterContext, power_W: np.ndarray, speed_min_now: float) -> np.ndarray:
    """ω_dmd = ω_OOL(P_ice,dmd) clipped to the speed window (eq. 4.24; ω̂_min now at l = 0)."""
    s = ctx.config.shaft
    w = np.interp(power_W, ctx.line.power_W, ctx.line.speed_rad_s)
    lo = np.full(w.shape, s.speed_min_rad_s)
    lo[0] = max(s.speed_min_rad_s, speed_min_now)
    return clip(w, lo, s.speed_max_rad_s)


def _windows(
    ctx: MasterContext, lin: MasterLinearization, table: Any, z: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """ICE torque window per step (eq. 4.25-4.30, 4.34, 4.59)."""
    b, p = ctx.config.battery, ctx.params
    w = lin.speed_rad_s
    soc_start = clip(np.concatenate([[lin.soc[0]], lin.soc[:-1]]), 0.0, 1.0)
    v0 = np.interp(soc_start, table.soc, table.ocv_V)
    r = np.interp(soc_start, table.soc, table.resistance_ohm)
    i_lo = np.maximum(b.current_min_A, (b.voltage_min_V - v0) / r)  # eq. 4.29-4.30
    i_hi = np.minimum(b.current_max_A, (b.voltage_max_V - v0) / r)
    k = np.where(np.abs(lin.k_I) > 1e-9, lin.k_I, -1e-9)
    t_map = ctx.isg.max_torque_Nm(w, clip(lin.voltage_V, b.voltage_min_V, b.voltage_max_V))
    isg_hi = np.minimum(t_map, lin.torque_isg_Nm + (i_lo - lin.current_A) / k)  # eq. 4.28
    isg_lo = np.maximum(-t_map, lin.torque_isg_Nm + (i_hi - lin.current_A) / k)  # eq. 4.27
    isg_lo = np.minimum(isg_lo, 0.0)
    isg_hi = np.maximum(isg_hi, 0.0)
    ice_max_map = ctx.engine.max_torque_Nm(w)  # incl. P_ice,max/ω (eq. 4.59)
    ice_min_map = np.minimum(p.power_min_W / w, ice_max_map)
    lo = np.minimum(np.maximum(ice_min_map, z - isg_hi), ice_max_map)  # eq. 4.25, clipped
    hi = np.maximum(np.minimum(ice_max_map, z - isg_lo), ice_min_map)  # eq. 4.26, clipped
    return lo, hi


class MasterQp(NamedTuple):
    """One QP of eq. 4.57 in ``½xᵀHx + qᵀx``, ``lb ≤ x ≤ ub``, ``l ≤ A x ≤ u``."""

    H: np.ndarray
    q: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    A: np.ndarray
    l: np.ndarray  # noqa: E741
    u: np.ndarray
    f: np.ndarray  # SoC(k+1..k+N_p) with ΔU = 0 (incl. Φ_z ΔZ)
    Phi_u: np.ndarray


def cost_least_squares(
    params: MasterMpcParameters,
    steps_s: np.ndarray,
    b: np.ndarray,
    f: np.ndarray,
    Phi_u: Any,
    memory: dict[str, Any] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``J_m − R_m‖ΔU‖² = ‖A_ls ΔU − b_ls‖²`` (eq. 4.50-4.51), SoC in %.

    ``memory`` (a dict kept over a run) holds the last terminal gain, the warm start of the
    next DARE (:func:`master_terminal_weight`)."""
    p = params
    n_p = steps_s.shape[0]
    ref = p.soc_target
    w = steps_s[: n_p - 1] / p.dt_s  # weight of SoC(k+i), i = 1..N_p−1
    scale = SOC_PERCENT * np.sqrt(p.q_m * w)[:, None]
    rows_A = [scale * Phi_u[: n_p - 1]]
    rows_b = [scale[:, 0] * (ref - f[: n_p - 1])]
    b_end = b[-1] * p.dt_s / steps_s[-1]  # b per t_s,m at the end of the horizon
    start = None if memory is None else memory.get("terminal_gain")
    P_m, K_m, _, _ = master_terminal_weight(b_end, p.q_m, p.r_m, start)  # eq. 4.51
    if memory is not None:
        memory["terminal_gain"] = K_m
    Lt = np.linalg.cholesky(P_m).T  # P_m = Lᵀ... x̃ᵀPx̃ = ‖Lᵀx̃‖²
    g = p.dt_s / steps_s[-1]
    T = SOC_PERCENT * np.array([[-g, g], [0.0, 1.0]])  # x̃ = T [SoC_{N-1}, SoC_N] − [0, ref]
    rows_A.append(Lt @ T @ Phi_u[n_p - 2 :])
    rows_b.append(Lt @ (np.array([0.0, SOC_PERCENT * ref]) - T @ f[n_p - 2 :]))
    return np.vstack(rows_A), np.concatenate(rows_b)


@functools.lru_cache(maxsize=4)
def _lower_ones(n: int) -> np.ndarray:
    """The lower triangle of ones: cumulative sums of the moves (read-only, shared)."""
    out = np.tril(np.ones((n, n)))
    out.flags.writeable = False
    return out


def build_master_qp(
    ctx: MasterContext,
    lin: MasterLinearization,
    table: Any,
    soc0: float,
    z: np.ndarray,
    load_torque_prev_Nm: float,
    torque_ice_prev_Nm: float,
) -> MasterQp:
    """The QP of eq. 4.57 on the linearisation ``lin`` (module docstring, step 4)."""
    p, steps = ctx.params, ctx.steps_s
    n_c = p.n_c
    b = lin.k_I * lin.k_batt
    Phi_u, Phi_z = master_prediction_matrices(b, n_c)  # eq. 4.55-4.56
    dz = np.empty_like(z)  # ΔZ_CD (eq. 4.77 form): np.diff(z, prepend=z(k−1)), without its
    dz[0] = z[0] - load_torque_prev_Nm  # per-call overhead
    np.subtract(z[1:], z[:-1], out=dz[1:])
    f = free_response(soc0, lin, load_torque_prev_Nm, torque_ice_prev_Nm) + Phi_z @ dz  # 4.52
    H = np.zeros((n_c + 1, n_c + 1))
    if ctx.economic is not None:  # fuel + value of charge (nrmm.control.mpc.master_economic)
        H[:n_c, :n_c], q_u = economic_cost_terms(
            ctx.economic, p, lin.speed_rad_s, lin.voltage_V, steps, z, torque_ice_prev_Nm, f,
            Phi_u,
        )  # fmt: skip
    else:  # eq. 4.50
        A_ls, b_ls = cost_least_squares(p, steps, b, f, Phi_u, ctx.dare_memory)
        H[:n_c, :n_c] = 2.0 * (A_ls.T @ A_ls + p.r_m * np.eye(n_c))
        q_u = -2.0 * A_ls.T @ b_ls
    H[n_c, n_c] = 2.0 * p.slack_quadratic
    q = np.concatenate([q_u, [p.slack_linear]])
    rate_lo, rate_hi = p.ice_rate_min_Nm_s * steps[:n_c], p.ice_rate_max_Nm_s * steps[:n_c]
    lb = np.concatenate([rate_lo, [0.0]])
    ub = np.concatenate([rate_hi, [np.inf]])
    lo, hi = _windows(ctx, lin, table, z)
    reach_hi, reach_lo = np.cumsum(rate_hi), np.cumsum(rate_lo)
    box_lo = np.minimum(lo[:n_c] - torque_ice_prev_Nm, reach_hi)  # reachable window
    box_hi = np.maximum(hi[:n_c] - torque_ice_prev_Nm, reach_lo)
    bat = ctx.config.battery
    n_p = steps.shape[0]
    A = np.empty((n_c + 2 * n_p, n_c + 1))
    A[:n_c, :n_c] = _lower_ones(n_c)  # M_m,u
    A[:n_c, n_c] = 0.0
    np.multiply(SOC_PERCENT, Phi_u, out=A[n_c : n_c + n_p, :n_c])  # M_m,y: SoC + ε >= SoC_min
    A[n_c : n_c + n_p, n_c] = 1.0
    A[n_c + n_p :, :n_c] = A[n_c : n_c + n_p, :n_c]  # M_m,y: SoC − ε <= SoC_max
    A[n_c + n_p :, n_c] = -1.0
    inf = np.full(n_p, np.inf)
    low = np.concatenate([box_lo, SOC_PERCENT * (bat.soc_min - f), -inf])
    high = np.concatenate([box_hi, inf, SOC_PERCENT * (bat.soc_max - f)])
    return MasterQp(H, q, lb, ub, A, low, high, f, Phi_u)


def solve_master_qp(solver: QpSolver, qp: MasterQp, n_window_rows: int) -> QpResult:
    """Solve the QP of eq. 4.57 in stages of rows: none (the rate bounds only), the ICE
    windows, all (with the soft SoC rows).

    Dropping constraints relaxes a QP: when a stage's optimum (whose slack is then 0) meets
    the rows it left out, it is the optimum of the full problem too (unique, H positive
    definite). DAQP's set-up time grows with the rows, and on the reference cycles the windows
    and the SoC limits rarely bind at the optimum, so the first stage usually decides.
    """
    for m in (0, n_window_rows):  # a failed stage is retried with more rows
        solver.setup(qp.H, qp.q, qp.lb, qp.ub, qp.A[:m], qp.l[:m], qp.u[:m])
        result = solver.solve()
        if result.ok:
            rows = qp.A[m:] @ result.x
            if (rows >= qp.l[m:]).all() and (rows <= qp.u[m:]).all():
                return result
    solver.setup(qp.H, qp.q, qp.lb, qp.ub, qp.A, qp.l, qp.u)
    return solver.solve()


def _shifted_plan(ctx: MasterContext, plan: MasterPlan) -> np.ndarray:
    """P_ice,dmd of ``plan`` one master step later on this step's instants."""
    t = ctx.offsets_s + ctx.params.dt_s
    return np.interp(t, plan.offsets_s, plan.power_ice_W)


def _fallback(
    ctx: MasterContext,
    plan_prev: MasterPlan | None,
    load_W: np.ndarray,
    meas: MasterMeasurement,
    reason: str,
) -> tuple[MasterPlan, MasterStatus]:
    """The previous plan shifted by one step, or the forecast load on the operating line."""
    p_max = ctx.config.engine.max_power_W
    if plan_prev is not None:
        power = _shifted_plan(ctx, plan_prev)
    else:
        power = clip(np.nan_to_num(load_W, nan=0.0), ctx.params.power_min_W, p_max)
    speed_min = meas.speed_min_rad_s if math.isfinite(meas.speed_min_rad_s) else 0.0
    w = _speed(ctx, power, speed_min)
    soc = np.full(power.shape, meas.soc)
    plan = MasterPlan(ctx.offsets_s, ctx.steps_s, w, power / w, power, load_W, soc)
    status = MasterStatus(f"fallback ({reason})", True, 0, False, 0, False, math.nan, 0, 0.0)
    return plan, status


def _finite(meas: MasterMeasurement) -> bool:
    return all(math.isfinite(v) for v in meas) and meas.speed_rad_s > 0


def master_step(
    ctx: MasterContext,
    solver: QpSolver,
    plan_prev: MasterPlan | None,
    meas: MasterMeasurement,
    load_W: np.ndarray,
    current_offset_A: float,
) -> tuple[MasterPlan, MasterStatus]:
    """One master step: outer loop over inner loop + QP (eq. 4.48-4.59); never raises."""
    if not _finite(meas) or not np.all(np.isfinite(load_W)):
        return _fallback(ctx, plan_prev, load_W, meas, "non-finite measurement or forecast")
    try:
        return _outer_loop(ctx, solver, plan_prev, meas, load_W, current_offset_A)
    except (ValueError, ArithmeticError, RuntimeError, np.linalg.LinAlgError) as exc:
        return _fallback(ctx, plan_prev, load_W, meas, f"{type(exc).__name__}: {exc}")


def _outer_loop(
    ctx: MasterContext,
    solver: QpSolver,
    plan_prev: MasterPlan | None,
    meas: MasterMeasurement,
    load_W: np.ndarray,
    current_offset_A: float,
) -> tuple[MasterPlan, MasterStatus]:
    p, bat = ctx.params, ctx.config.battery
    p_max = ctx.config.engine.max_power_W
    table = battery_table(ctx.pack, meas.battery_degC)
    eta = (bat.charge_efficiency, bat.discharge_efficiency)
    z_prev = meas.load_power_W / meas.speed_rad_s
    p_ice_now = meas.torque_ice_Nm * meas.speed_rad_s  # P_ice(k), measured
    power = (
        _shifted_plan(ctx, plan_prev)
        if plan_prev is not None
        else clip(load_W, p.power_min_W, p_max)
    )
    # T_ice(k) of eq. 4.58: measured; with the economic cost the plan's own ICE power now
    # (module docstring of nrmm.control.mpc.master_economic: the ISG follows the plan)
    p_ice_plan_W = p_ice_now
    if ctx.economic is not None and plan_prev is not None:
        p_ice_plan_W = float(power[0])
    inner_total, inner_ok, dp, qp_it = 0, True, math.inf, 0
    converged, outer, step_norms, inner_norms = False, 0, [], []
    for outer in range(1, p.outer_iterations + 1):  # noqa: B007 (reported)
        w = _speed(ctx, power, meas.speed_min_rad_s)
        z = load_W / w
        u_prev = p_ice_plan_W / w[0]  # T_ice(k) of eq. 4.58 at the demanded speed (same power)
        lin = linearize(
            ctx.fit, table, bat.capacity_Ah, eta, meas.soc, meas.voltage_V, w,
            z - power / w, ctx.steps_s, current_offset_A, p.inner_tolerance_V,
            p.inner_iterations,
        )  # fmt: skip
        inner_total += lin.iterations
        inner_norms.append(lin.step_norms_V)
        inner_ok = inner_ok and lin.converged
        qp = build_master_qp(ctx, lin, table, meas.soc, z, z_prev, u_prev)
        result = solve_master_qp(solver, qp, p.n_c)
        qp_it += result.iterations
        if not result.ok:
            return _fallback(ctx, plan_prev, load_W, meas, f"QP {result.status}")
        du = result.x[: p.n_c]
        u = u_prev + np.cumsum(np.concatenate([du, np.zeros(p.n_p - p.n_c)]))  # eq. 4.58
        power_new = clip(w * u, p.power_min_W, p_max)  # eq. 4.59
        dp = float(np.max(np.abs(power_new - power)))
        step_norms.append(float(np.linalg.norm(power_new - power)))
        power = power_new
        soc = qp.f + qp.Phi_u @ du
        slack = float(result.x[p.n_c])
        if dp < p.outer_tolerance_W:
            converged = True
            break
    # the plan keeps the speeds of the last QP, so its torques meet that QP's constraints
    plan = MasterPlan(ctx.offsets_s, ctx.steps_s, w, power / w, power, load_W, soc)
    status = MasterStatus(
        "solved", False, outer, converged, inner_total, inner_ok, dp, qp_it, max(slack, 0.0),
        tuple(step_norms), tuple(inner_norms),
    )  # fmt: skip
    return plan, status


class MasterMpc:
    """Stateful wrapper: context, QP solver, previous plan, current offset, step statistics.

    Parameters
    ----------
    params : MasterMpcParameters
    plant : ParallelHybridPlant
        Its engine, ISG, pack and configuration are the master's models.
    backend : str
        QP backend (DAQP default).
    solver : QpSolver, optional
        A ready solver (tests inject failing ones); overrides ``backend``.
    """

    def __init__(
        self,
        params: MasterMpcParameters,
        plant: HybridPlant,
        backend: str = "daqp",
        solver: QpSolver | None = None,
    ) -> None:
        self.params = params
        self.context = MasterContext.build(params, plant)
        # a new QP every step, which ends with no active row on about 99 % of the steps of the
        # reference cycles: the free minimiser first spares most of the backend's set-ups
        self.solver = solver if solver is not None else make_qp_solver(backend, free_first=True)
        self.backend = getattr(self.solver, "backend", type(self.solver).__name__)
        self.reset()

    def reset(self) -> None:
        """Forget the plan, the offset and the statistics."""
        self.plan_: MasterPlan | None = None
        self.current_offset_A_ = 0.0
        self.step_times_s_: list[float] = []
        self.step_cpu_s_: list[float] = []
        self.statuses_: list[MasterStatus] = []
        self.fallback_count_ = 0
        self.forecast_failed_ = False

    def _update_offset(self, meas: MasterMeasurement) -> None:
        """δI: low-passed measured minus fitted mean current over the last interval."""
        fitted = self.context.fit.current_scalar_A(
            meas.mean_speed_rad_s, meas.mean_torque_isg_Nm, meas.mean_voltage_V
        )
        err = meas.mean_current_A - fitted
        if not math.isfinite(err):
            return
        p = self.params
        new = (1.0 - p.offset_filter) * self.current_offset_A_ + p.offset_filter * err
        self.current_offset_A_ = float(min(max(new, -p.offset_max_A), p.offset_max_A))

    def step(self, meas: MasterMeasurement, forecaster: Any) -> MasterPlan:
        """One master step with the load forecast of ``forecaster`` (a LoadForecaster)."""
        start = time.perf_counter()
        cpu = time.thread_time()  # read inside the wall-clock interval, so cpu <= wall
        if self.plan_ is not None:
            self._update_offset(meas)
        ctx = self.context
        self.forecast_failed_ = False
        try:
            load = forecast_means(
                forecaster, ctx.offsets_s, ctx.steps_s, self.params.forecast_points
            )
        except (ValueError, ArithmeticError, RuntimeError):  # a broken forecaster: fallback
            load = np.full(ctx.steps_s.shape, np.nan)
            self.forecast_failed_ = True
        plan, status = master_step(ctx, self.solver, self.plan_, meas, load, self.current_offset_A_)
        self.plan_ = plan
        self.statuses_.append(status)
        self.fallback_count_ += status.fallback
        cpu_s = time.thread_time() - cpu
        self.step_times_s_.append(time.perf_counter() - start)
        self.step_cpu_s_.append(cpu_s)
        return plan
