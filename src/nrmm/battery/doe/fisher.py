r"""Optimal model-based design of experiments for LMN cell models (section 2.3, eq. 2.9-2.23).

The design variable is the current profile ``U = [I(0) … I(N-1)]`` (A). For a reference
:class:`~nrmm.battery.models.cell.LmnCellModel` the features (coulomb-counted SoC, hysteresis,
relaxation input) are computed from ``U`` exactly as the model computes them, the free run
gives the simulated output ``ŷ`` (normalised, fed back) and

.. math::
    \psi(k) = [\Phi_1(k)\varphi^T(k) \dots \Phi_M(k)\varphi^T(k)]^T  \quad (2.9)\\
    \mathcal I = \sigma^{-2}\,\Psi^T\Psi  \quad (2.10\text{-}2.12)\\
    J_D = \log\det \mathcal I \to \max_U  \quad (2.14, 2.16)

for the samples ``k = L … N-1`` after the model's largest lag ``L`` (the first ``L`` outputs are
the fixed initial condition, by default the model's rest output at the start SoC). Everything
is in the model's normalised scales (``σ`` too: ``noise_std_V`` divided by the output range).

**Gradient** (eq. 2.17-2.22) by reverse accumulation (an adjoint), not the O(N²) forward
sensitivities ``dŷ(k)/dU(r)`` of eq. 2.20:

1. ``∂J/∂Ψ = 2 Ψ (ΨᵀΨ)⁻¹`` (eq. 2.18 for the log-det);
2. its pull-back onto the regressors ``φ(k)`` and the validities ``Φ_i(k)`` (eq. 2.21);
3. the output lags: the adjoint ``λ`` of the fed-back recursion (eq. 2.20) runs backward in
   time, ``λ(k) = b(k) + Σ_j a_j(k+j) λ(k+j)``, solved by the same chunked LTV solver as the
   free run (:func:`nrmm.battery.models.recursion.solve_ltv_recursion` on reversed time);
4. the validity derivatives ``∂Φ_i/∂z = Φ_i (g_i - Σ_l Φ_l g_l)``, ``g_i = -(z - c_i)/σ_i²``,
   and the chain to the current: SoC by the reversed cumulative sum of eq. 2.33, the relaxation
   input by the transposed filter (eq. 2.7), a current partition directly. The hysteresis state
   and the temperature are piecewise constant in ``U`` (derivative zero).

One value-and-gradient costs a few forward-run equivalents, O(N · M · p).

The optimiser of eq. 2.23 is :mod:`nrmm.battery.doe.optimizer`.

References: J. Unger, TU Wien 2015, section 2.3; C. Hametner et al. (2013), "Optimal experiment
design based on local model networks and multilayer perceptron networks".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from scipy.linalg import solve_triangular
from scipy.signal import lfilter

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.features import (
    HYST_COLUMN,
    KNEE_COLUMN,
    KNEE_SUFFIX,
    OCV_COLUMN,
    OVERPOTENTIAL_COLUMN,
    RELAX_COLUMN,
    SOC_COLUMN,
    knee_factor,
    knee_factor_slope,
    lowpass_column,
    ocv_curve_slope,
    overpotential_slope,
)
from nrmm.battery.models.lmn import OUTPUT_COLUMN
from nrmm.battery.models.recursion import solve_ltv_recursion
from nrmm.battery.models.validity import centers_and_sigmas, memberships

__all__ = [
    "Sensitivities",
    "criteria",
    "design_frame",
    "fisher_information",
    "log_det_and_gradient",
    "rest_output_V",
    "sensitivities",
]

CURRENT = "current_A"
_CONSTANT_COLUMNS = (HYST_COLUMN, "temperature_degC")  # zero derivative w.r.t. the current


@dataclass(frozen=True)
class Sensitivities:
    """Forward quantities of one design: ``Ψ`` (K, M·p) of eq. 2.11 and what built it."""

    psi: np.ndarray
    phi: np.ndarray  # validities Φ (K, M)
    regressors: np.ndarray  # φ(k) (K, p): output lags (simulated), input lags, bias
    y_norm: np.ndarray  # free-run output, normalised (N,)
    frame: pd.DataFrame  # the features the model saw


def design_frame(
    model: LmnCellModel,
    current_A: np.ndarray,
    soc_start: float,
    temperature_degC: float = 22.5,
    hysteresis_start: float = -1.0,
) -> pd.DataFrame:
    """The model's feature table for a current profile (``time_s, current_A, temperature_degC``)."""
    model._check_fitted()
    if model.structure_.hysteresis_soc_span is not None:
        raise ValueError(
            f"doe: structure {model.structure_.name!r} has a hysteresis state driven by the "
            "charge, whose derivative w.r.t. the current this design leaves out; use a "
            "reference with the sign state (hysteresis_soc_span None)"
        )
    current_A = np.asarray(current_A, float)
    if current_A.ndim != 1 or current_A.size <= model.network_.max_lag + 1:
        raise ValueError(
            f"current_A: expected a 1-D profile longer than {model.network_.max_lag + 1} samples, "
            f"got shape {current_A.shape}"
        )
    if not np.isfinite(current_A).all():
        raise ValueError("current_A: expected finite values")
    if not 0.0 <= soc_start <= 1.0:
        raise ValueError(f"soc_start: expected a SoC in [0, 1], got {soc_start}")
    table = pd.DataFrame(
        {
            "time_s": model.dt_s_ * np.arange(current_A.size),
            CURRENT: current_A,
            "temperature_degC": np.full(current_A.size, float(temperature_degC)),
        }
    )
    table.attrs.update(soc_start=float(soc_start), hysteresis_start=float(hysteresis_start))
    return model.features(table)


def rest_output_V(
    model: LmnCellModel,
    soc_start: float,
    temperature_degC: float = 22.5,
    hysteresis_start: float = -1.0,
) -> float:
    """Steady-state model output at rest (zero current) at the start SoC: the default ``y_init``."""
    net = model.network_
    frame = design_frame(
        model, np.zeros(net.max_lag + 2), soc_start, temperature_degC, hysteresis_start
    )
    mu, total = memberships(net.partition_matrix(frame)[-1:], net.lower, net.upper, net.k_sigma)
    phi = mu[0] / total[0]
    x_u = net.exogenous_regressors(frame)[-1]
    n = net.output_order
    gain = phi @ net.theta[:, :n].sum(axis=1)
    if not gain < 1.0:
        raise ValueError(f"reference model: no rest output (Σ a = {gain:g} >= 1: not stable)")
    y = (phi @ (net.theta[:, n:] @ x_u)) / (1.0 - gain)
    return float(net.denormalise_output(y))


def sensitivities(
    model: LmnCellModel,
    current_A: np.ndarray,
    soc_start: float,
    temperature_degC: float = 22.5,
    hysteresis_start: float = -1.0,
    y_init_V: float | None = None,
) -> Sensitivities:
    """Parameter sensitivities ``ψ(k) = [Φ_i(k) φ(k)]`` (eq. 2.9) along the free run."""
    net = model.network_
    frame = design_frame(model, current_A, soc_start, temperature_degC, hysteresis_start)
    if y_init_V is None:
        y_init_V = rest_output_V(model, soc_start, temperature_degC, hysteresis_start)
    lag, n = net.max_lag, net.output_order
    mu, total = memberships(net.partition_matrix(frame)[lag:], net.lower, net.upper, net.k_sigma)
    phi = mu / total[:, None]  # eq. 2.4
    x_u = net.exogenous_regressors(frame)
    a = phi @ net.theta[:, :n]  # eq. 2.3: Σ_i Φ_i a_i
    e = np.einsum("km,km->k", phi, x_u @ net.theta[:, n:].T)
    y0 = np.full(lag, net.normalise(OUTPUT_COLUMN, np.array(y_init_V)))
    y = solve_ltv_recursion(
        np.vstack([np.zeros((lag, n)), a]), np.concatenate([np.zeros(lag), e]), y0
    )
    regressors = np.hstack([net.output_regressors(y), x_u])  # φ(k), eq. 2.1
    psi = (phi[:, :, None] * regressors[:, None, :]).reshape(phi.shape[0], -1)  # eq. 2.9
    return Sensitivities(psi, phi, regressors, y, frame)


def fisher_information(psi: np.ndarray, noise_std: float = 1.0) -> np.ndarray:
    """``I = Ψᵀ Ψ / σ²`` (eq. 2.10-2.12); ``noise_std`` in the same scale as ``Ψ``."""
    psi = np.asarray(psi, float)
    if psi.ndim != 2:
        raise ValueError(f"psi: expected shape (N, n_parameters), got {psi.shape}")
    if not noise_std > 0.0:
        raise ValueError(f"noise_std: expected > 0, got {noise_std}")
    return psi.T @ psi / noise_std**2  # eq. 2.12


def criteria(fim: np.ndarray) -> dict[str, float]:
    """A (eq. 2.13, trace of the inverse), D as ``log det`` (eq. 2.14), E (eq. 2.15).

    A singular FIM gives ``A = inf`` and ``log_det = -inf``.
    """
    fim = np.asarray(fim, float)
    if fim.ndim != 2 or fim.shape[0] != fim.shape[1]:
        raise ValueError(f"fim: expected a square matrix, got shape {fim.shape}")
    eig = np.linalg.eigvalsh(0.5 * (fim + fim.T))
    regular = eig[0] > 0.0
    return {
        "A": float(np.sum(1.0 / eig)) if regular else float("inf"),  # eq. 2.13
        "log_det": float(np.sum(np.log(eig))) if regular else float("-inf"),  # eq. 2.14
        "E": float(eig[0]),  # eq. 2.15
    }


def log_det_and_gradient(
    model: LmnCellModel,
    current_A: np.ndarray,
    soc_start: float,
    temperature_degC: float = 22.5,
    hysteresis_start: float = -1.0,
    y_init_V: float | None = None,
    noise_std_V: float = 1e-3,
    gradient: bool = True,
    active: np.ndarray | None = None,
    prior_information: float = 0.0,
) -> tuple[float, np.ndarray | None]:
    """``J_D = log det I`` and ``dJ_D/dI(r)`` for every sample (1/A), by reverse accumulation.

    ``active`` (indices of local models) restricts the FIM to the parameters of those models:
    a design that never visits a partition carries no information on its parameters, and the
    full FIM would be singular. ``prior_information`` (``1/σ_ϑ²`` per normalised parameter)
    adds a weak prior, ``I + I_prior``: Bayesian D-optimality (Chaloner and Verdinelli, 1995),
    for parameters a short sequence cannot separate (a local model's SoC term and bias while
    the SoC hardly moves); 0 (default): the plain FIM. Returns ``(-inf, None)`` when the
    (restricted) information matrix is singular.
    """
    net = model.network_
    sens = sensitivities(model, current_A, soc_start, temperature_degC, hysteresis_start, y_init_V)
    low, high = net.scalers[OUTPUT_COLUMN]
    sigma = noise_std_V / (high - low)
    # QR of Ψ instead of the Gram matrix: the FIM squares the condition number of Ψ
    n_models, p = sens.phi.shape[1], net.n_parameters
    keep = np.arange(n_models) if active is None else np.asarray(active, int)
    if keep.ndim != 1 or keep.size == 0 or keep.min() < 0 or keep.max() >= n_models:
        raise ValueError(f"active: expected indices of local models 0..{n_models - 1}, got {keep}")
    columns = (keep[:, None] * p + np.arange(p)[None, :]).reshape(-1)
    psi = sens.psi[:, columns]
    if prior_information < 0.0:
        raise ValueError(f"prior_information: expected >= 0, got {prior_information}")
    if prior_information > 0.0:  # I + I_prior = [Ψ; σ√I_prior·1]ᵀ[Ψ; σ√I_prior·1] / σ²
        prior_rows = sigma * np.sqrt(prior_information) * np.eye(psi.shape[1])
        q, r = np.linalg.qr(np.vstack([psi, prior_rows]))
        q = q[: psi.shape[0]]  # Ψ = Q_top R: dJ/dΨ = 2 Ψ (RᵀR)⁻¹ = 2 Q_top R⁻ᵀ
    else:
        q, r = np.linalg.qr(psi)
    diag = np.abs(np.diag(r))
    if diag.size < psi.shape[1] or not np.all(diag > 1e-12 * max(diag.max(), 1e-300)):
        return float("-inf"), None
    value = 2.0 * float(np.sum(np.log(diag))) - diag.size * np.log(sigma**2)  # log det, eq. 2.14
    if not gradient:
        return value, None
    # eq. 2.18 for the log-det: dJ/dΨ = 2 Ψ (ΨᵀΨ)⁻¹ = 2 Q R⁻ᵀ
    big_g = np.zeros(sens.psi.shape)
    big_g[:, columns] = 2.0 * solve_triangular(r, q.T).T
    big_g = big_g.reshape((*sens.phi.shape, p))
    return value, _pull_back(model, sens, big_g, np.asarray(current_A, float))


def _pull_back(
    model: LmnCellModel, sens: Sensitivities, big_g: np.ndarray, current: np.ndarray
) -> np.ndarray:
    """Adjoint of eq. 2.19-2.22: ``Σ_k tr(G_kᵀ dψ(k)/dU(r))`` for every ``r``."""
    net = model.network_
    lag, n, theta = net.max_lag, net.output_order, net.theta
    n_samples = current.size
    phi, reg = sens.phi, sens.regressors
    w = np.einsum("km,kmp->kp", phi, big_g)  # adjoint on φ(k) through Φ_i φ (eq. 2.21, 1st)
    bar_phi = np.einsum("kmp,kp->km", big_g, reg)  # adjoint on Φ_i(k) (eq. 2.21, 2nd)
    # output lags: the backward recursion of the fed-back output (adjoint of eq. 2.20)
    b = np.zeros(n_samples)
    for j in range(1, n + 1):
        b[lag - j : n_samples - j] += w[:, j - 1]
    lam = _adjoint_recursion(phi @ theta[:, :n], b[lag:])
    bar_xu = w[:, n:] + lam[:, None] * (phi @ theta[:, n:])
    bar_phi += lam[:, None] * (reg @ theta.T)  # ∂ŷ(k)/∂Φ_i = local output ŷ_i(k)
    grad = np.zeros(n_samples)
    # input lags (eq. 2.19: the Kronecker deltas)
    col = 0
    for term in net.inputs:
        bar_u = np.zeros(n_samples)
        for j in range(term.delay, term.delay + term.order + 1):
            bar_u[lag - j : n_samples - j] += bar_xu[:, col]
            col += 1
        grad += _to_current(model, term.column, bar_u / _span(net, term.column), current, sens)
    # validities (eq. 2.21): dΦ_i/dz_s = Φ_i (g_is - Σ_l Φ_l g_ls)
    centers, sigmas = centers_and_sigmas(net.lower, net.upper, net.k_sigma)
    z = net.partition_matrix(sens.frame)[lag:]
    for s, column in enumerate(net.partition_columns):
        if column in _CONSTANT_COLUMNS:
            continue
        g = -(z[:, s : s + 1] - centers[None, :, s]) / sigmas[None, :, s] ** 2
        g_bar = np.sum(phi * g, axis=1, keepdims=True)
        bar_z = np.zeros(n_samples)
        bar_z[lag:] = np.sum(bar_phi * phi * (g - g_bar), axis=1)
        grad += _to_current(model, column, bar_z / _span(net, column), current, sens)
    return grad


def _adjoint_recursion(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``λ(k) = b(k) + Σ_j a_j(k+j) λ(k+j)`` (``λ = 0`` past the end), by the forward solver
    on reversed time."""
    k_count, n = a.shape
    coef = np.zeros((n + k_count, n))
    for j in range(1, n + 1):
        tau = np.arange(j, k_count)
        coef[n + tau, j - 1] = a[k_count - 1 - tau + j, j - 1]
    rhs = np.concatenate([np.zeros(n), b[::-1]])
    return solve_ltv_recursion(coef, rhs, np.zeros(n))[n:][::-1]


def _to_current(
    model: LmnCellModel, column: str, bar: np.ndarray, current: np.ndarray, sens: Sensitivities
) -> np.ndarray:
    """Chain an adjoint on a physical feature signal to the current samples."""
    if column == CURRENT:
        return bar
    if column == OVERPOTENTIAL_COLUMN:  # I0·asinh(I/I0), pointwise in the current
        scale = model.structure_.overpotential_scale_A
        if scale is None:
            raise ValueError(f"doe: the model reads {OVERPOTENTIAL_COLUMN} but has no scale")
        return bar * overpotential_slope(current, scale)
    if column in _CONSTANT_COLUMNS:
        return np.zeros_like(bar)
    if column in (OCV_COLUMN, KNEE_COLUMN):  # functions of the SoC: through their slope
        return _to_current(model, SOC_COLUMN, bar * _soc_slope(model, column, sens), current, sens)
    if column.endswith(KNEE_SUFFIX):  # κ(SoC) · x: the product rule
        base = column.removesuffix(KNEE_SUFFIX)
        x = sens.frame[base].to_numpy(float)
        knee = knee_factor(sens.frame[SOC_COLUMN].to_numpy(float), _knee_soc(model))
        through_soc = bar * x * _soc_slope(model, KNEE_COLUMN, sens)
        return _to_current(model, base, bar * knee, current, sens) + _to_current(
            model, SOC_COLUMN, through_soc, current, sens
        )
    if column == SOC_COLUMN:  # eq. 2.33: SoC(k) = SoC(0) + Σ_{r=1..k} t_s η(I_r) I_r / Q
        eta = np.where(current > 0.0, model.coulombic_efficiency_, 1.0)
        out = model.dt_s_ / (3600.0 * model.capacity_Ah_) * eta * np.cumsum(bar[::-1])[::-1]
        out[0] = 0.0
        return out
    if column == RELAX_COLUMN:  # eq. 2.7: relax = (τ/t_s) F(ΔI); adjoint = reversed filter
        tau = model.relaxation_time_constant_s_
        if tau is None:
            raise ValueError("doe: the model uses relax_A but states no relaxation time constant")
        a = np.exp(-model.dt_s_ / (tau / 3.0))
        out = bar[::-1] * (tau / model.dt_s_)
        for _ in range(3):
            out = lfilter([1.0 - a], [1.0, -a], out)
        bar_inc = out[::-1]
        bar_inc[0] = 0.0  # ΔI(0) = 0 (prepend of the first sample)
        grad = bar_inc.copy()
        grad[:-1] -= bar_inc[1:]
        return grad
    for tau in model.structure_.lowpass_time_constants_s:
        if column == lowpass_column(tau):  # a first-order lag: its adjoint is the reversed lag
            alpha = np.exp(-model.dt_s_ / tau)
            return lfilter([1.0 - alpha], [1.0, -alpha], bar[::-1])[::-1]
    known = [CURRENT, SOC_COLUMN, RELAX_COLUMN, OCV_COLUMN, KNEE_COLUMN, *_CONSTANT_COLUMNS]
    raise ValueError(
        f"doe: the derivative of feature {column!r} w.r.t. the current is not known; expected "
        f"one of {known}, a low pass or a knee product"
    )


def _soc_slope(model: LmnCellModel, column: str, sens: Sensitivities) -> np.ndarray:
    """d(column)/d(SoC) per sample of a feature that is a function of the SoC: the OCV curve
    (the slope of its segment; zero where it is held beyond its ends) or the knee factor
    ``κ = s_0/(max(SoC, -s_0/2) + s_0)``."""
    soc = sens.frame[SOC_COLUMN].to_numpy(float)
    if column == OCV_COLUMN:
        curve = model.structure_.ocv_curve
        if curve is None:
            raise ValueError(f"doe: the model reads {OCV_COLUMN} but has no ocv_curve")
        outside = (soc < curve[0][0]) | (soc > curve[0][-1])  # held flat there
        return np.where(outside, 0.0, ocv_curve_slope(soc, curve))
    return knee_factor_slope(soc, _knee_soc(model))


def _knee_soc(model: LmnCellModel) -> float:
    s0 = model.structure_.knee_soc
    if s0 is None:
        raise ValueError("doe: the model reads knee terms but has no knee_soc")
    return float(s0)


def _span(net: Any, column: str) -> float:
    low, high = net.scalers[column]
    return high - low
