r"""The per-sample arithmetic of the fuzzy SoC observer, compiled (numba).

One call of :func:`observer_sample` takes one measured sample ``(I, V, T, Δt)``, updates the
network's input features recursively (the SoC, the current lags, the low-passed currents
``i_τ(k) = α i_τ(k-1) + (1-α) I(k)``, the relaxation input's three stages, the hysteresis
state, the held temperature, the knee factor ``κ`` of the a-priori SoC and its products with
current-like signals), and runs the filter step of eq. 2.42-2.44:

.. math::
    x^*(k) = \bar A\, \hat x(k-1) + B\,Δ(k),\qquad
    \hat y(k) = \sum_i \Phi_i\,(a_i \hat x(k-1) + b_i u_{aug}(k)),\qquad
    \hat x(k) = x^*(k) + \bar K\,(y(k) - \hat y(k)),\quad \bar K = \sum_i \Phi_i K_i

(for ``n ≥ 1`` the first entry of ``x*`` is ``ŷ``). The validities are formed from the
partition point of the sample (``validity_at = prior``: with the a-priori SoC
``ŝ(k-1) + Δ(k)``) or of the previous sample (``previous``). The covariance of the estimation
error of this fixed-gain filter is propagated alongside (Joseph form, valid for any gain):

.. math::
    P^- = \bar A P \bar A^T + \bar Q,\qquad
    P = (I - \bar K \bar C) P^- (I - \bar K \bar C)^T + R\, \bar K \bar K^T

with the validity-blended ``Q_i`` and ``C_i``; its SoC entry gives the estimate's standard
deviation. **Start-up** (option): after a reset to an uncertain guess the gain is the one of
the propagated covariance, ``K = P⁻ C̄ᵀ / (C̄ P⁻ C̄ᵀ + R)``, instead of the local steady-state
gains (designed for the steady state, they would take minutes to correct a 50 % error), until
the SoC variance ``P⁻[s, s]`` has fallen to ``h`` times the blended steady-state variance of the
local filters ``Σ Φ_i P_i[s, s]`` (the hand-over ratio ``h > 1``: with the optimal gain the
variance approaches the steady state from above and reaches it only asymptotically); from then
on (latched until the next reset) the blended local gains. During the start-up of a network
without output states the measurement update is iterated (Gauss-Newton, the iterated extended
Kalman update, :func:`_iterated_update`): at a wrong guess where the local OCV is steep the
linearised first correction stops short while the covariance collapses, and the estimate then
crawls for an hour. **Bounds**: a corrected state is projected onto the box ``[-m, 1 + m]``
for the SoC entries and the plausible normalised voltage range for the output entries
(estimate projection; the covariance is not changed).

**An OCV curve in Q** (``n = 0``): each local model's output adds ``Σ_j b_{ocv,ij} g(x⁻_j)``,
the curve at the a-priori SoC states (exact: the free run), and the output row ``C̄`` of the
covariance propagation and of the start-up gain is the blended ``C_i + b_{ocv,i} g'(x⁻)`` at
the a-priori estimate (the extended Kalman filter's row); the iterated update evaluates ``h``
and its row at every iterate. The local steady-state gains stay those designed at the local
models' SoC centres (:mod:`~nrmm.battery.estimation.fuzzy_design`). The curve's value and
segment slope (:func:`ocv_value_slope`) are compiled here, not in a module of their own:
numba's cache does not notice a change of a compiled function in another file.

Compiled because a Python loop of these few hundred flops costs tens of microseconds per
sample, and a BMS runs it every sample; the batch run
(:func:`observer_run`) loops over the *same* function, so batch and streaming agree exactly.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nrmm.battery.models.features import charge_hysteresis_step

__all__ = [
    "KIND_CURRENT",
    "KIND_HYST",
    "KIND_HYST_CHARGE",
    "KIND_KNEE",
    "KIND_KNEE_PRODUCT",
    "KIND_LOWPASS",
    "KIND_OVERPOTENTIAL",
    "KIND_RELAX",
    "KIND_TEMPERATURE",
    "SCAL_HANDED_OVER",
    "observer_run",
    "observer_sample",
    "ocv_value_slope",
]

KIND_CURRENT, KIND_LOWPASS, KIND_RELAX, KIND_HYST, KIND_TEMPERATURE = range(5)
# the knee factor κ of the a-priori SoC (param unused), and κ times the signal whose index is
# the param (a signal of lower index, so it is already updated when the product is formed)
KIND_KNEE, KIND_KNEE_PRODUCT = 5, 6
KIND_OVERPOTENTIAL = 7  # I0·asinh(I/I0), I0 the param (features.overpotential_current)
KIND_HYST_CHARGE = 8  # the hysteresis state driven by the charge, its span in As the param

# entries of the float configuration vector ``cfg``
CFG_CAPACITY_AS, CFG_ETA, CFG_DT, CFG_V_LOW, CFG_V_SPAN, CFG_V_MIN, CFG_V_MAX = range(7)
CFG_SOC_LOW, CFG_SOC_SPAN, CFG_R, CFG_SOC_MARGIN, CFG_HANDOVER, CFG_Y_MIN, CFG_Y_MAX = range(7, 14)
CFG_KNEE_SOC = 14  # s_0 of the knee factor (features.knee_factor); 0 without knee terms
# entries of the integer configuration vector ``icfg``
ICFG_N_OUTPUT, ICFG_SOC_INDEX, ICFG_MAX_LAG, ICFG_PREVIOUS, ICFG_STARTUP, ICFG_ITERATIONS = range(6)
ICFG_OCV = 6  # 1: an OCV curve in Q (ocv_coef, ocv_soc, ocv_norm), 0: none (arrays unused)
# entries of the scalar state ``scal``
SCAL_SEEN, SCAL_V_HAT, SCAL_SOC_SD, SCAL_HANDED_OVER = range(4)

FLAG_SOC_OUTSIDE, FLAG_VOLTAGE_IMPLAUSIBLE, FLAG_CURRENT_MISSING, FLAG_TIME_IRREGULAR = 1, 2, 4, 8


@njit(cache=True, nogil=True)
def _update_features(
    hist, filt, sig_kind, sig_param, sig_low, sig_span, current, temperature, dt, dt_model, irr,
    soc, knee_soc,
):  # fmt: skip
    """Shift the normalised signal history one sample and add this sample's values (``soc``:
    the a-priori SoC of the sample, for the knee terms)."""
    n_sig, width = hist.shape
    knee = 0.0
    if knee_soc > 0.0:  # features.knee_factor
        knee = knee_soc / (max(soc, -0.5 * knee_soc) + knee_soc)
    for s in range(n_sig):
        for j in range(width - 1, 0, -1):
            hist[s, j] = hist[s, j - 1]
        kind = sig_kind[s]
        if kind == KIND_CURRENT:
            value = current
        elif kind == KIND_LOWPASS:
            step = dt if irr else dt_model
            alpha = math.exp(-step / sig_param[s])
            filt[s, 0] = alpha * filt[s, 0] + (1.0 - alpha) * current
            value = filt[s, 0]
        elif kind == KIND_RELAX:
            a = math.exp(-dt_model / (sig_param[s] / 3.0))
            increment = current - filt[s, 3]
            filt[s, 3] = current
            filt[s, 0] = a * filt[s, 0] + (1.0 - a) * increment
            filt[s, 1] = a * filt[s, 1] + (1.0 - a) * filt[s, 0]
            filt[s, 2] = a * filt[s, 2] + (1.0 - a) * filt[s, 1]
            value = filt[s, 2] * (sig_param[s] / dt_model)
        elif kind == KIND_HYST:
            if abs(current) > sig_param[s]:
                filt[s, 0] = 1.0 if current > 0.0 else -1.0
            value = filt[s, 0]
        elif kind == KIND_HYST_CHARGE:  # features.hysteresis_state with a charge span
            step = dt if irr else dt_model
            filt[s, 0] = charge_hysteresis_step(filt[s, 0], current, step, sig_param[s])
            value = filt[s, 0]
        elif kind == KIND_KNEE:
            value = knee
        elif kind == KIND_OVERPOTENTIAL:
            value = sig_param[s] * math.asinh(current / sig_param[s])
        elif kind == KIND_KNEE_PRODUCT:
            base = int(sig_param[s])
            value = knee * (hist[base, 0] * sig_span[base] + sig_low[base])
        else:  # temperature, held while missing
            if math.isfinite(temperature):
                filt[s, 0] = temperature
            value = filt[s, 0]
        hist[s, 0] = (value - sig_low[s]) / sig_span[s]


@njit(cache=True, nogil=True)
def ocv_value_slope(soc, points, values):
    """``(g(soc), g'(soc))`` of the piecewise-linear curve ``(points, values)``: the value as
    ``np.interp`` (held at the end values beyond the points), the slope of the segment
    ``[s_j, s_{j+1})`` holding ``soc`` (at a breakpoint the one to its right), beyond the ends
    that of the end segment (:mod:`~nrmm.battery.estimation.fuzzy_design`)."""
    last = points.size - 1
    if soc <= points[0]:
        return values[0], (values[1] - values[0]) / (points[1] - points[0])
    if soc >= points[last]:
        return values[last], (values[last] - values[last - 1]) / (points[last] - points[last - 1])
    low, high = 0, last  # points[low] <= soc < points[high]
    while high - low > 1:
        mid = (low + high) // 2
        if points[mid] <= soc:
            low = mid
        else:
            high = mid
    slope = (values[high] - values[low]) / (points[high] - points[low])
    return slope * (soc - points[low]) + values[low], slope


@njit(cache=True, nogil=True)
def _matvec(A, x):
    """``A @ x`` as plain loops: the matrices here are tiny, a BLAS call costs more."""
    out = np.zeros(A.shape[0])
    for r in range(A.shape[0]):
        acc = 0.0
        for c in range(A.shape[1]):
            acc += A[r, c] * x[c]
        out[r] = acc
    return out


@njit(cache=True, nogil=True)
def _sandwich(A, P, Q):
    """``A P Aᵀ + Q`` as plain loops."""
    n = A.shape[0]
    AP = np.zeros((n, n))
    for r in range(n):
        for c in range(n):
            acc = 0.0
            for j in range(n):
                acc += A[r, j] * P[j, c]
            AP[r, c] = acc
    out = Q.copy()
    for r in range(n):
        for c in range(n):
            acc = 0.0
            for j in range(n):
                acc += AP[r, j] * A[c, j]
            out[r, c] += acc
    return out


@njit(cache=True, nogil=True)
def observer_sample(
    x, P, hist, filt, scal,
    a_row, b_row, K, C, ocv_coef, ocv_soc, ocv_norm, Q, p_steady, shared, centers, inv_sigma2,
    part_sig, sig_kind, sig_param, sig_low, sig_span, reg_sig, reg_lag, cfg, icfg,
    current, voltage, temperature, dt, correct,
):  # fmt: skip
    """One sample; updates the state arrays in place, returns ``(soc, soc_sd, v_hat, flags)``.

    ``soc`` is the internal (unbounded) SoC; ``v_hat`` the a-priori voltage in V. ``C`` holds
    the output rows' part linear in the state; with an OCV curve (``icfg[ICFG_OCV]``)
    ``ocv_coef`` (M, n_x) the curve term's coefficient at each SoC state, ``ocv_soc`` and
    ``ocv_norm`` the curve's SoC points and normalised voltages.
    """
    n_x = x.size
    n = icfg[ICFG_N_OUTPUT]
    s_idx = icfg[ICFG_SOC_INDEX]
    seen = int(scal[SCAL_SEEN])
    flags = 0
    if seen > 0 and not dt > 0.0:  # a repeated sample: hold the estimate
        return x[s_idx], scal[SCAL_SOC_SD], scal[SCAL_V_HAT], FLAG_TIME_IRREGULAR
    dt_model = cfg[CFG_DT]
    irregular = seen > 0 and dt > 1.5 * dt_model
    if irregular:
        flags |= FLAG_TIME_IRREGULAR
    if not math.isfinite(current):
        flags |= FLAG_CURRENT_MISSING
        current = 0.0
    plausible = math.isfinite(voltage) and cfg[CFG_V_MIN] <= voltage and voltage <= cfg[CFG_V_MAX]
    if not plausible:
        flags |= FLAG_VOLTAGE_IMPLAUSIBLE
    delta = 0.0
    if seen > 0:
        eta = cfg[CFG_ETA] if current > 0.0 else 1.0
        delta = dt / cfg[CFG_CAPACITY_AS] * eta * current  # eq. 2.33
    _update_features(
        hist, filt, sig_kind, sig_param, sig_low, sig_span, current, temperature, dt, dt_model,
        irregular, x[s_idx] + delta, cfg[CFG_KNEE_SOC],
    )  # fmt: skip
    y_meas = (voltage - cfg[CFG_V_LOW]) / cfg[CFG_V_SPAN] if plausible else 0.0
    x_prior = _matvec(shared, x)
    x_prior[s_idx] += delta
    m_models = a_row.shape[0]
    if seen < icfg[ICFG_MAX_LAG]:  # initial condition: the measured voltages, no correction
        if n >= 1:
            x_prior[0] = y_meas if plausible else x[0]
        P[:, :] = _sandwich(shared, P, Q[0])
        v_hat = voltage if plausible else scal[SCAL_V_HAT]
        return _finish(x, P, x_prior, scal, seen, s_idx, v_hat, flags)
    # validities (eq. 2.4-2.5) at the partition point of this sample or the previous one
    lag = icfg[ICFG_PREVIOUS]
    soc_v = x[s_idx] if lag == 1 else x[s_idx] + delta
    phi = _validities(soc_v, hist, lag, part_sig, centers, inv_sigma2, cfg)
    # u_aug (eq. 2.38): the exogenous regressors, the constant 1, Δ
    n_reg = reg_sig.size
    u = np.empty(n_reg + 2)
    for r in range(n_reg):
        u[r] = hist[reg_sig[r], reg_lag[r]]
    u[n_reg] = 1.0
    u[n_reg + 1] = delta
    local = _matvec(a_row, x) + _matvec(b_row, u)  # each local model's one-step output
    y_hat = p_ss = 0.0
    k_bar, c_bar, a_blend = np.zeros(n_x), np.zeros(n_x), np.zeros(n_x)
    q_bar = np.zeros((n_x, n_x))
    has_ocv = icfg[ICFG_OCV] == 1
    if has_ocv:  # the curve at the a-priori SoC states, its row linearised there
        for r in range(n_x):
            g, slope = ocv_value_slope(x_prior[r], ocv_soc, ocv_norm)
            for i in range(m_models):
                local[i] += ocv_coef[i, r] * g
                c_bar[r] += phi[i] * ocv_coef[i, r] * slope
    for i in range(m_models):
        w = phi[i]
        y_hat += w * local[i]  # eq. 2.43-2.44
        p_ss += w * p_steady[i]
        for r in range(n_x):
            k_bar[r] += w * K[i, r]
            c_bar[r] += w * C[i, r]
            a_blend[r] += w * a_row[i, r]
            for c in range(n_x):
                q_bar[r, c] += w * Q[i, r, c]
    a_bar = shared.copy()
    if n >= 1:
        a_bar[0, :] = a_blend
        x_prior[0] = y_hat
    if not math.isfinite(y_hat):  # never NaN: keep the state, count the charge
        x_prior = x.copy()
        x_prior[s_idx] += delta
        return _finish(x, P, x_prior, scal, seen, s_idx, scal[SCAL_V_HAT], flags)
    p_prior = _sandwich(a_bar, P, q_bar)
    v_hat = y_hat * cfg[CFG_V_SPAN] + cfg[CFG_V_LOW]
    iterate = False
    if icfg[ICFG_STARTUP] == 1 and scal[SCAL_HANDED_OVER] == 0.0:
        if p_prior[s_idx, s_idx] <= cfg[CFG_HANDOVER] * p_ss:
            scal[SCAL_HANDED_OVER] = 1.0  # converged: the local gains from here on
        else:
            iterate = n == 0 and icfg[ICFG_ITERATIONS] > 1
            # start-up: the SoC is still more uncertain than in the steady state of the local
            # filters, so their gains would be too small; the gain of the propagated covariance
            pc = _matvec(p_prior, c_bar)
            cpc = 0.0
            for r in range(n_x):
                cpc += c_bar[r] * pc[r]
            k_bar = pc / (cpc + cfg[CFG_R])
    if correct and plausible:
        if iterate:  # start-up without output states: relinearise at the estimate
            x_post, k_bar, c_bar = _iterated_update(
                x_prior, p_prior, y_meas, C, b_row, u, hist, lag, x[s_idx], part_sig, centers,
                inv_sigma2, cfg, s_idx, icfg[ICFG_ITERATIONS], has_ocv, ocv_coef, ocv_soc,
                ocv_norm,
            )  # fmt: skip
        else:
            x_post = x_prior + k_bar * (y_meas - y_hat)  # eq. 2.42
        if math.isfinite(x_post.sum()):
            x_prior = x_post
            gain = np.empty((n_x, n_x))
            noise = np.empty((n_x, n_x))
            for r in range(n_x):
                for c in range(n_x):
                    gain[r, c] = (1.0 if r == c else 0.0) - k_bar[r] * c_bar[c]
                    noise[r, c] = cfg[CFG_R] * k_bar[r] * k_bar[c]
            p_prior = _sandwich(gain, p_prior, noise)
    if correct:
        _project(x_prior, n, cfg)
    P[:, :] = 0.5 * (p_prior + p_prior.T)
    return _finish(x, P, x_prior, scal, seen, s_idx, v_hat, flags)


@njit(cache=True, nogil=True)
def _validities(soc, hist, lag, part_sig, centers, inv_sigma2, cfg):
    """``Φ_i`` (eq. 2.4-2.5) at the partition point with the SoC ``soc`` (fraction) and the
    other partition signals ``lag`` samples back."""
    m_models = centers.shape[0]
    z_soc = (soc - cfg[CFG_SOC_LOW]) / cfg[CFG_SOC_SPAN]
    log_mu = np.zeros(m_models)
    for d in range(part_sig.size):
        z = z_soc if part_sig[d] < 0 else hist[part_sig[d], lag]
        for i in range(m_models):
            r = z - centers[i, d]
            log_mu[i] -= 0.5 * inv_sigma2[i, d] * r * r
    phi = np.exp(log_mu - log_mu.max())
    return phi / phi.sum()


@njit(cache=True, nogil=True)
def _iterated_update(
    x_prior, p_prior, y_meas, C, b_row, u, hist, lag, soc_previous, part_sig, centers,
    inv_sigma2, cfg, s_idx, iterations, has_ocv, ocv_coef, ocv_soc, ocv_norm,
):  # fmt: skip
    """The iterated (Gauss-Newton) measurement update of a network without output states:
    ``x_{j+1} = x⁻ + K_j (y − h(x_j) − H_j (x⁻ − x_j))``, ``K_j = P⁻ H_jᵀ / (H_j P⁻ H_jᵀ + R)``
    with ``h(x) = Σ Φ_i(x) (C_i x + D_i u)`` and ``H_j = Σ Φ_i(x_j) C_i`` at the iterate (the
    first iterate is the plain update); with an OCV curve ``h`` adds ``Σ Φ_i(x) b_{ocv,i} g(x)``
    and ``H_j`` its row ``Σ Φ_i(x_j) b_{ocv,i} g'(x_j)`` (the validities' own SoC derivative is
    left out of ``H_j``, as without a curve). Returns the estimate, the last gain and output
    row."""
    n_x, m_models, n_u = x_prior.size, C.shape[0], b_row.shape[1]
    exo = np.zeros(m_models)  # D_i u: every regressor but the SoC's
    for i in range(m_models):
        for c in range(n_u - 1):
            exo[i] += b_row[i, c] * u[c]
    x_j = x_prior.copy()
    k, h = np.zeros(n_x), np.zeros(n_x)
    for _ in range(iterations):
        soc = soc_previous if lag == 1 else x_j[s_idx]
        phi = _validities(soc, hist, lag, part_sig, centers, inv_sigma2, cfg)
        y_j = 0.0
        h[:] = 0.0
        for i in range(m_models):
            local = exo[i]
            for r in range(n_x):
                local += C[i, r] * x_j[r]
                h[r] += phi[i] * C[i, r]
            y_j += phi[i] * local
        if has_ocv:
            for r in range(n_x):
                g, slope = ocv_value_slope(x_j[r], ocv_soc, ocv_norm)
                for i in range(m_models):
                    w = phi[i] * ocv_coef[i, r]
                    y_j += w * g
                    h[r] += w * slope
        pc = _matvec(p_prior, h)
        residual, s = y_meas - y_j, cfg[CFG_R]
        for r in range(n_x):
            s += h[r] * pc[r]
            residual -= h[r] * (x_prior[r] - x_j[r])
        k = pc / s
        x_next = x_prior + k * residual
        _project(x_next, 0, cfg)
        step = 0.0
        for r in range(n_x):
            step = max(step, abs(x_next[r] - x_j[r]))
        x_j = x_next
        if step < 1e-12:
            break
    return x_j, k, h


@njit(cache=True, nogil=True)
def _project(x, n, cfg):
    """Bound the state in place: the outputs to the plausible voltage range, the SoC entries
    to [-margin, 1 + margin] (the estimate projection of constrained Kalman filtering)."""
    for r in range(x.size):
        low, high = (
            (cfg[CFG_Y_MIN], cfg[CFG_Y_MAX])
            if r < n
            else (-cfg[CFG_SOC_MARGIN], 1.0 + cfg[CFG_SOC_MARGIN])
        )
        x[r] = min(max(x[r], low), high)


@njit(cache=True, nogil=True)
def _finish(x, P, x_new, scal, seen, s_idx, v_hat, flags):
    x[:] = x_new
    soc = x[s_idx]
    if soc < 0.0 or soc > 1.0:
        flags |= FLAG_SOC_OUTSIDE
    soc_sd = math.sqrt(max(P[s_idx, s_idx], 0.0))
    scal[SCAL_SEEN] = seen + 1
    scal[SCAL_V_HAT] = v_hat
    scal[SCAL_SOC_SD] = soc_sd
    return soc, soc_sd, v_hat, flags


@njit(cache=True, nogil=True)
def observer_run(
    x, P, hist, filt, scal,
    a_row, b_row, K, C, ocv_coef, ocv_soc, ocv_norm, Q, p_steady, shared, centers, inv_sigma2,
    part_sig, sig_kind, sig_param, sig_low, sig_span, reg_sig, reg_lag, cfg, icfg,
    current, voltage, temperature, dt, correct, out, flags,
):  # fmt: skip
    """:func:`observer_sample` for every row; ``out`` (N, 3): SoC, its SD, ``v_hat``."""
    for k in range(current.size):
        soc, sd, v_hat, f = observer_sample(
            x, P, hist, filt, scal, a_row, b_row, K, C, ocv_coef, ocv_soc, ocv_norm, Q, p_steady,
            shared, centers, inv_sigma2, part_sig, sig_kind, sig_param, sig_low, sig_span,
            reg_sig, reg_lag, cfg, icfg,
            current[k], voltage[k], temperature[k], dt[k], correct,
        )  # fmt: skip
        out[k, 0] = soc
        out[k, 1] = sd
        out[k, 2] = v_hat
        flags[k] = f
