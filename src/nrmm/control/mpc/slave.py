"""The slave MPC of section 4.3.4: cost eq. 4.38, terminal weight eq. 4.39, prediction eq. 4.40,
constraints eq. 4.44, problem eq. 4.45; a pure step function and a thin stateful wrapper.

Every 10 ms the slave turns the demands ``(ω_dmd, T_ice,dmd, T_isg,dmd)`` (master MPC, or the
``hybrid-rule`` stand-in) into the set-points ``u = [T_ice,set, T_isg,set]``:

.. math::
    J_s = Q_s \\sum_{i=1}^{n_p-1} (\\omega_{dmd} - \\omega(k+i))^2
        + \\sum_{i=0}^{n_c-1} \\Delta u^T R_s \\Delta u
        + \\sum_{i=0}^{n_c-1} \\Delta\\tilde u^T \\tilde R_s \\Delta\\tilde u
        + \\tilde x_s(k+n_p)^T P_s \\tilde x_s(k+n_p)
        + \\rho_2 \\varepsilon^2 + \\rho_1 \\varepsilon

with ``Δũ = [T_ice,dmd, T_isg,dmd] − u(k+i)`` (the deviation term that makes the torque split
unique), ``x̃_s = x_s − [0 0 0 ω_dmd]`` (the terminal weight acts on the tracking error, as the
stability section's ``−K_s(x_s − x_s*)``), and the slack ε of the soft speed limits.
In the QP form ``½ xᵀHx + qᵀx`` with ``x = [ΔU; ε]``, ``H`` is constant (set up once) and

``q = G_x x_s + G_z ΔZ + g_r ω_dmd + G_d (u_dmd − u(k−1))``

is a few matrix-vector products per step. A failed solve falls back to the previous plan
shifted by one sample, clipped to the rate and input windows; the status says so.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from nrmm.control.mpc.constraints import (
    Phlegmatisation,
    RateBounds,
    SlaveConstraintParameters,
    SlaveLimits,
    constraint_matrix,
    constraint_vectors,
    phlegmatisation_rate_Nm_s,
    phlegmatisation_step,
    rate_bounds,
)
from nrmm.control.mpc.qp import QpResult, QpSolver, make_qp_solver
from nrmm.control.mpc.slave_kernel import fill_state_vector
from nrmm.control.mpc.slave_model import (
    SlaveModel,
    dare_terminal_weight,
    prediction_matrices,
    slave_model,
)
from nrmm.powertrain.parameters import PowertrainConfig

__all__ = [
    "SlaveMpc",
    "SlaveMpcParameters",
    "SlaveMpcProblem",
    "SlaveState",
    "SlaveStatus",
    "build_slave_problem",
    "slave_step",
]

_NO_PREDICTION = np.empty(0)  # predicted_load_increments_Nm None: persistence


@dataclass(frozen=True)
class SlaveMpcParameters:
    """Tuning of the slave (Table 5.1 defaults) and its constraint parameters.

    ``move_weight_divisor`` divides Table 5.1's move weights R_s and R̃_s against Q_s in the
    SI cost of eq. 4.38 (:attr:`torque_weight_scale`). The dissertation does not state the
    weights' units: read in SI as they stand (divisor 1), the slave takes 6-9 s to settle after
    a speed step, where its Fig. 4.4 reaches the terminal set within about 25 samples; with the
    speed in rpm (divisor (30/π)² ≈ 91.2) it settles in 0.8 s, but ECMS, whose speed demands
    lie on the floor, then runs below it, and the ISG's faster moves overrun the battery current
    limit. ``python experiments/exp_slave_tuning.py`` compares the readings and scalings on
    generated training cycles. The slack weights ρ are this package's, per rad/s.
    """

    n_p: int = 25
    n_c: int = 25
    q_s: float = 100.0
    r_s: tuple[float, float] = (10.0, 2.0)
    r_tilde_s: tuple[float, float] = (0.5, 1.0)
    slack_linear: float = 1e5  # ρ_1, per rad/s: exact penalty of the soft speed limits
    slack_quadratic: float = 1e4  # ρ_2
    lag: str = "eq4.10"
    move_weight_divisor: float = 1.0
    constraints: SlaveConstraintParameters = field(default_factory=SlaveConstraintParameters)

    def __post_init__(self) -> None:
        if not (
            isinstance(self.n_p, int)
            and isinstance(self.n_c, int)
            and 1 <= self.n_c <= self.n_p
            and self.n_p >= 2
        ):
            raise ValueError(
                f"slave: expected integers 1 <= n_c <= n_p, n_p >= 2, got n_p={self.n_p!r}, "
                f"n_c={self.n_c!r}"
            )
        if not self.q_s > 0 or min(self.r_s) <= 0 or min(self.r_tilde_s) < 0:
            raise ValueError(
                f"slave: expected Q_s > 0, R_s > 0, R̃_s >= 0, got {self.q_s!r}, {self.r_s!r}, "
                f"{self.r_tilde_s!r}"
            )
        divisor = self.move_weight_divisor
        if not (isinstance(divisor, int | float) and math.isfinite(divisor) and divisor > 0):
            raise ValueError(
                f"slave: move_weight_divisor: expected a finite number > 0, got {divisor!r}"
            )
        if not (self.slack_linear > 0 and self.slack_quadratic > 0):
            raise ValueError(
                f"slave: expected positive slack weights, got {self.slack_linear!r}, "
                f"{self.slack_quadratic!r}"
            )

    @property
    def torque_weight_scale(self) -> float:
        """The factor on R_s and R̃_s in the SI cost of eq. 4.38."""
        return 1.0 / self.move_weight_divisor

    @classmethod
    def from_config(cls, config: PowertrainConfig, **overrides: Any) -> SlaveMpcParameters:
        """Table 5.1 tuning from the powertrain configuration's ``[controller]`` section, and
        its ICE rate rule: with ``phlegmatisation = "constant"`` the rate limit is
        ``torque_gradient_max_Nm_s`` at every sample (base and relaxed limit alike)."""
        c = config.controller
        kwargs: dict[str, Any] = {
            "n_p": c.horizon_slave,
            "n_c": c.horizon_slave,
            "q_s": c.q_slave,
            "r_s": tuple(c.r_slave),
            "r_tilde_s": tuple(c.r_tilde_slave),
            "move_weight_divisor": c.slave_move_weight_divisor,
        }
        if c.phlegmatisation == "constant":
            g = c.torque_gradient_max_Nm_s
            kwargs["constraints"] = SlaveConstraintParameters(
                ice_rate_max_Nm_s=g, ice_rate_relaxed_Nm_s=g
            )
        kwargs.update(overrides)
        return cls(**kwargs)


@dataclass(frozen=True)
class SlaveMpcProblem:
    """Everything constant about the slave QP, built once by :func:`build_slave_problem`."""

    model: SlaveModel
    params: SlaveMpcParameters
    F: np.ndarray
    Phi_u: np.ndarray
    Phi_z: np.ndarray
    P_s: np.ndarray
    K_s: np.ndarray
    H: np.ndarray
    G_x: np.ndarray
    G_z: np.ndarray
    g_r: np.ndarray
    G_d: np.ndarray
    M: np.ndarray
    speed_rows: np.ndarray
    slack_linear: float
    G: np.ndarray  # [G_x G_z g_r G_d]: q_u = G [x_s; ΔZ; ω_dmd; u_dmd − u(k−1)]
    S: np.ndarray  # [F Φ_z] on the speed rows: free speed = S [x_s; ΔZ]
    GS: np.ndarray  # [G 0; 0 ρ_1; S 0]: q and the free speed from one product with [v; 1]
    # per phlegmatisation limit (N·m/s): the constant parts of γ_s and the increments per
    # sample, filled as they are needed (:func:`_rates`)
    rate_cache: dict[float, tuple[RateBounds, tuple[float, ...]]] = field(
        default_factory=dict, compare=False, repr=False
    )


def build_slave_problem(model: SlaveModel, params: SlaveMpcParameters) -> SlaveMpcProblem:
    """Prediction matrices, DARE terminal weight and the constant QP data."""
    n_p, n_c = params.n_p, params.n_c
    F, Phi_u, Phi_z = prediction_matrices(model.A_s, model.B_s, model.C_s, model.E_s, n_p, n_c)
    R = np.diag(params.r_s) * params.torque_weight_scale
    P_s, K_s = dare_terminal_weight(model.A_s, model.B_s, model.C_s, params.q_s, R)  # eq. 4.39
    n_x = model.A_s.shape[0]
    W = np.zeros((F.shape[0], F.shape[0]))
    W[: n_p - 1, : n_p - 1] = params.q_s * np.eye(n_p - 1)  # Q_s on ω(k+1..k+n_p−1)
    W[n_p - 1 :, n_p - 1 :] = P_s  # V_f,s = x̃ᵀ P_s x̃
    e_r = np.zeros(F.shape[0])
    e_r[: n_p - 1] = 1.0
    e_r[n_p - 1 + n_x - 1] = 1.0  # the y entry of x_s(k+n_p)
    R_bar = np.kron(np.eye(n_c), R)
    Rt_bar = np.kron(np.eye(n_c), np.diag(params.r_tilde_s) * params.torque_weight_scale)
    L = np.kron(np.tril(np.ones((n_c, n_c))), np.eye(2))
    T = np.kron(np.ones((n_c, 1)), np.eye(2))
    H_u = 2.0 * (Phi_u.T @ W @ Phi_u + R_bar + L.T @ Rt_bar @ L)  # eq. 4.38
    n = H_u.shape[0]
    H = np.zeros((n + 1, n + 1))
    H[:n, :n] = 0.5 * (H_u + H_u.T)
    H[n, n] = 2.0 * params.slack_quadratic
    speed_rows = np.concatenate([np.arange(n_p - 1), [n_p - 1 + n_x - 1]])
    G_x = 2.0 * Phi_u.T @ W @ F
    G_z = 2.0 * Phi_u.T @ W @ Phi_z
    g_r = -2.0 * Phi_u.T @ W @ e_r
    G_d = -2.0 * L.T @ Rt_bar @ T
    G = np.hstack([G_x, G_z, g_r[:, None], G_d])
    S = np.hstack([F[speed_rows], Phi_z[speed_rows]])
    return SlaveMpcProblem(
        model=model,
        params=params,
        F=F,
        Phi_u=Phi_u,
        Phi_z=Phi_z,
        P_s=P_s,
        K_s=K_s,
        H=H,
        G_x=G_x,
        G_z=G_z,
        g_r=g_r,
        G_d=G_d,
        M=constraint_matrix(Phi_u[speed_rows], n_c),
        speed_rows=speed_rows,
        slack_linear=params.slack_linear,
        G=G,
        S=S,
        GS=_stacked_products(G, S, params.slack_linear),
    )


def _stacked_products(G: np.ndarray, S: np.ndarray, slack_linear: float) -> np.ndarray:
    """``[G 0; 0 ρ_1; S 0]`` over ``[v; 1]``: q (with the slack's ρ_1) and the free speed."""
    n_u, n_v = G.shape
    out = np.zeros((n_u + 1 + S.shape[0], n_v + 1))
    out[:n_u, :n_v] = G
    out[n_u, n_v] = slack_linear
    out[n_u + 1 :, : S.shape[1]] = S
    return out


class SlaveState(NamedTuple):
    """Controller memory between samples."""

    x_prev: np.ndarray  # x_d(k−1) = [ω, T_ice, T_isg]
    u_prev: np.ndarray  # u(k−1)
    z_prev: float  # T_load(k−1)
    plan: np.ndarray  # ΔU of the last successful solve (zeros before the first)
    phlegmatisation: Phlegmatisation


class SlaveStatus(NamedTuple):
    """What one slave step did."""

    status: str  # "solved" or "fallback: <reason>"
    fallback: bool
    iterations: int
    rate_max_Nm_s: float  # the phlegmatisation limit used this sample
    slack_rad_s: float  # speed-limit violation the plan accepted (0 when feasible)


def initial_slave_state(
    problem: SlaveMpcProblem, x_d: np.ndarray, load_torque_Nm: float
) -> SlaveState:
    """Memory for a start at rest in ``x_d`` (Δx = 0, u(k−1) = the measured torques)."""
    x = np.asarray(x_d, float)
    return SlaveState(
        x.copy(),
        x[1:].copy(),
        float(load_torque_Nm),
        np.zeros(2 * problem.params.n_c),
        Phlegmatisation(),
    )


def _rates(
    problem: SlaveMpcProblem, phleg: Phlegmatisation
) -> tuple[RateBounds, tuple[float, ...], float]:
    """The rate bounds at this sample's phlegmatisation limit (built once per limit), the
    increments per sample ``(δ_min,ice, δ_min,isg, δ_max,ice, δ_max,isg)`` and the limit."""
    c = problem.params.constraints
    rate = phlegmatisation_rate_Nm_s(phleg, c)
    cached = problem.rate_cache.get(rate)
    if cached is None:
        dt = problem.model.dt_s
        d_lo = (c.ice_rate_min_Nm_s * dt, -c.isg_rate_max_Nm_s * dt)
        d_hi = (rate * dt, c.isg_rate_max_Nm_s * dt)
        cached = rate_bounds(d_lo, d_hi, problem.params.n_c), (*d_lo, *d_hi)
        problem.rate_cache[rate] = cached
    return cached[0], cached[1], rate


def _first_window(
    limits: SlaveLimits, u_prev: tuple[float, float], d: tuple[float, ...]
) -> tuple[float, float, float, float]:
    """Inputs allowed at this sample: rate window ∩ reachable input window,
    ``(lo_ice, lo_isg, hi_ice, hi_isg)``; ``d`` as :func:`_rates` gives it."""
    u0, u1 = u_prev
    lo0, hi0 = min(limits.ice_min_Nm, u0 + d[2]), max(limits.ice_max_Nm, u0 + d[0])
    lo1, hi1 = min(limits.isg_min_Nm, u1 + d[3]), max(limits.isg_max_Nm, u1 + d[1])
    return max(lo0, u0 + d[0]), max(lo1, u1 + d[1]), min(hi0, u0 + d[2]), min(hi1, u1 + d[3])


def slave_step(
    problem: SlaveMpcProblem,
    solver: QpSolver,
    state: SlaveState,
    x_d: np.ndarray,
    load_torque_Nm: float,
    predicted_load_increments_Nm: np.ndarray | None,
    demand: tuple[float, float, float],
    limits: SlaveLimits,
) -> tuple[SlaveState, np.ndarray, SlaveStatus]:
    """One sample of the slave MPC (eq. 4.45): ``(state, u = [T_ice,set, T_isg,set], status)``.

    Parameters
    ----------
    problem, solver : from :func:`build_slave_problem`; ``solver`` set up on ``problem.H``/``M``.
    state : SlaveState
    x_d : ndarray (3,)
        Measured ``[ω, T_ice, T_isg]`` at k.
    load_torque_Nm : float
        T_load(k) = P_load(k)/ω(k).
    predicted_load_increments_Nm : ndarray (n_p − 1,) or None
        Δz(k+1..k+n_p−1) from the load prediction (eq. 4.77 in torque); None: persistence.
    demand : (ω_dmd, T_ice,dmd, T_isg,dmd)
    limits : SlaveLimits
    """
    p = problem.params
    x = np.array(x_d, float)  # a copy: the state keeps it
    u_prev = state.u_prev
    u0, u1 = u_prev.tolist()
    w_dmd, t_ice_dmd, t_isg_dmd = demand
    n_p = p.n_p
    # v = [x_s; ΔZ; ω_dmd; u_dmd − u(k−1); 1] with x_s = [Δx_d(k); y(k)] (eq. 4.35); the 1
    # carries the slack's linear cost into q; ΔZ = [Δz(k) measured; ΔZ_LP (eq. 4.40, 4.77) or
    # zeros (persistence: the load stays)]
    v = np.empty(4 + n_p + 4)
    predicted = _NO_PREDICTION
    if predicted_load_increments_Nm is not None:
        predicted = np.asarray(predicted_load_increments_Nm, float)
        if predicted.shape != (n_p - 1,):
            raise ValueError(
                f"predicted_load_increments_Nm: expected shape ({n_p - 1},) or None, got "
                f"{predicted.shape}"
            )
    fill_state_vector(
        v, x, state.x_prev, float(load_torque_Nm - state.z_prev), predicted,
        (float(w_dmd), float(t_ice_dmd - u0), float(t_isg_dmd - u1)),
    )  # fmt: skip
    n_q = problem.H.shape[0]
    qs = problem.GS.dot(v)  # one product for both (dot: less call overhead than @)
    q = qs[:n_q]  # eq. 4.38 through eq. 4.40, and ρ_1 of the slack
    free_speed = qs[n_q:]  # ω with ΔU = 0
    rates, d, rate = _rates(problem, state.phlegmatisation)
    lb, ub, low, high = constraint_vectors(limits, rates, u_prev, free_speed)
    try:
        solver.update(q=q, lb=lb, ub=ub, l=low, u=high)
        result = solver.solve()
    except ValueError as exc:  # non-finite measurement or demand: never stop the loop
        result = QpResult(np.full(q.shape, np.nan), f"failed (bad QP data: {exc})")
    except (RuntimeError, ArithmeticError) as exc:  # a solver that raises: the same fallback
        result = QpResult(np.full(q.shape, np.nan), f"failed ({type(exc).__name__}: {exc})")
    if result.ok:
        plan, slack = result.x[:-1], float(result.x[-1])
        du0, du1 = float(plan[0]), float(plan[1])
        status, fallback = "solved", False
    else:  # safe move: the previous plan shifted by one sample, clipped below
        du0, du1 = float(state.plan[2]), float(state.plan[3])
        plan, slack = np.append(state.plan[2:], [0.0, 0.0]), 0.0
        status, fallback = f"fallback: {result.status}", True
    lo0, lo1, hi0, hi1 = _first_window(limits, (u0, u1), d)
    u = np.array([min(max(u0 + du0, lo0), hi0), min(max(u1 + du1, lo1), hi1)])
    phleg = phlegmatisation_step(
        state.phlegmatisation, float(u[0]) - u0, problem.model.dt_s, p.constraints
    )
    new = SlaveState(x, u, float(load_torque_Nm), plan, phleg)
    return new, u, SlaveStatus(status, fallback, result.iterations, rate, max(slack, 0.0))


class SlaveMpc:
    """Stateful wrapper: builds the problem, owns the QP workspace and the step statistics.

    Parameters
    ----------
    params : SlaveMpcParameters, optional
    config : PowertrainConfig, optional
        Θ, τ_ice, τ_isg and t_s (default: the shipped Table 5.1 configuration).
    backend : str
        QP backend (:data:`nrmm.control.QP_BACKENDS`).
    solver : QpSolver, optional
        A ready solver object (tests inject failing ones); overrides ``backend``.
    """

    def __init__(
        self,
        params: SlaveMpcParameters | None = None,
        config: PowertrainConfig | None = None,
        backend: str = "daqp",
        solver: QpSolver | None = None,
    ) -> None:
        self.config = config if config is not None else PowertrainConfig()
        self.params = params if params is not None else SlaveMpcParameters.from_config(self.config)
        c = self.config
        model = slave_model(
            c.dt_s, c.shaft.inertia_kg_m2, c.engine.tau_s, c.isg.tau_s, lag=self.params.lag
        )
        self.problem = build_slave_problem(model, self.params)
        self.solver = solver if solver is not None else make_qp_solver(backend)
        self.backend = getattr(self.solver, "backend", type(self.solver).__name__)

    def reset(self, x_d: np.ndarray, load_torque_Nm: float) -> None:
        """Set the QP up (once per run) and start from rest at ``x_d``."""
        n = self.problem.H.shape[0]
        m = self.problem.M.shape[0]
        inf = np.full(m, np.inf)
        self.solver.setup(
            self.problem.H,
            np.zeros(n),
            np.full(n, -np.inf),
            np.full(n, np.inf),
            self.problem.M,
            -inf,
            inf,
        )
        self.state_ = initial_slave_state(self.problem, x_d, load_torque_Nm)
        self.step_times_s_: list[float] = []
        self.fallback_count_ = 0
        self.last_status_: SlaveStatus | None = None

    def step(
        self,
        x_d: np.ndarray,
        load_torque_Nm: float,
        predicted_load_increments_Nm: np.ndarray | None,
        demand: tuple[float, float, float],
        limits: SlaveLimits,
    ) -> np.ndarray:
        """Set-points for this sample; timing and fallbacks are recorded."""
        start = time.perf_counter()
        self.state_, u, status = slave_step(
            self.problem,
            self.solver,
            self.state_,
            x_d,
            load_torque_Nm,
            predicted_load_increments_Nm,
            demand,
            limits,
        )
        self.step_times_s_.append(time.perf_counter() - start)
        self.fallback_count_ += status.fallback
        self.last_status_ = status
        return u
