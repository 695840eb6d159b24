r"""The fuzzy SoC observer of section 2.6.2: the LMN in augmented state space, local Kalman gains.

Symbols (filterpy style): ``x`` state, ``A, B, C`` the local state-space matrices, ``K`` the
steady-state Kalman gain of a local model, ``P`` its DARE solution, ``Q, R`` the process and
measurement noise covariances (tuning parameters), ``Φ`` the validities, ``e`` the innovation.

**Augmented state** (eq. 2.34, indexed so that ``x(k)`` holds everything known after sample k):

.. math::
    x(k) = [\,y(k) \dots y(k-n+1)\;\; s(k) \dots s(k-L+1)\,]^T,\qquad L = \max(1, d_s + m_s)

with ``y`` the *normalised* voltage of the LMN and ``s`` the *physical* SoC (0..1); the SoC
input of the network (order ``m_s``, dead time ``d_s``) is normalised inside the matrices: its
parameters ``b_{s,j}`` enter ``A_i`` divided by the SoC span and the offset
``-Σ_j b_{s,j} s_{lo}/span`` is folded into the bias column of ``B_i`` (the dissertation's
"additional term" for a normalised integrator). The integrator row is eq. 2.33,
``s(k) = s(k-1) + Δ(k)`` with ``Δ(k) = η t_s I(k) / Q_c`` the last entry of ``u_aug`` (2.37);
the other entries of ``u_aug`` (eq. 2.38) are the network's other regressors and the constant 1.

.. math::
    x(k) = \sum_i \Phi_i\, (A_i x(k-1) + B_i u(k)),\quad y(k) = C x(k),\ C = [1\ 0 \dots 0]
    \quad (2.39\text{-}2.41)

Only the first row of ``A_i``/``B_i`` differs between local models (the shift and integrator
rows are shared), so a step costs three products of length ``M``. **Filter** (eq. 2.42-2.44):
``x*_i = A_i x̂(k-1) + B_i u(k)``, ``ŷ = Σ Φ_i C x*_i``,
``x̂(k) = Σ Φ_i (x*_i + K_i (y(k) − ŷ))``; ``K_i`` from the DARE of each local model
(eq. 2.45-2.46, :func:`scipy.linalg.solve_discrete_are`), computed once in
:func:`design_observer`.

**Validities.** ``validity_at="prior"`` (default) evaluates ``Φ_i`` at the partition point of
sample k with the a-priori SoC ``ŝ(k-1) + Δ(k)``: known before ``y(k)`` is measured, and exactly
what :meth:`LocalModelNetwork.simulate` does, so with ``K = 0`` the observer reproduces the
free run. ``validity_at="previous"`` is eq. 2.39/2.42 literally: ``Φ_i(k-1)`` at the partition
point of sample k-1 with ``ŝ(k-1)``.

**Robustness.** The internal state may leave [0, 1] (a 200 % start); the SoC handed out is
bounded to [0, 1] and flagged (:data:`FLAG_SOC_OUTSIDE`). A missing or implausible voltage skips
the correction, a missing current counts no charge, a repeated sample (zero time step) is
skipped, a dropped one integrates over the longer step; each is flagged. The estimate is never
NaN: a step that would produce a non-finite state keeps the prior.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from nrmm.battery.estimation.base import (
    FLAG_CURRENT_MISSING,
    FLAG_SOC_OUTSIDE,
    FLAG_TIME_IRREGULAR,
    FLAG_VOLTAGE_IMPLAUSIBLE,
    SocTrajectory,
)
from nrmm.battery.estimation.coulomb import coulomb_soc
from nrmm.battery.models.features import SOC_COLUMN, add_features
from nrmm.battery.models.lmn import OUTPUT_COLUMN
from nrmm.battery.models.validity import centers_and_sigmas

__all__ = [
    "FuzzySocObserver",
    "ObserverDesign",
    "design_observer",
    "observer_step",
]

CHUNK = 4096  # samples per block of the precomputed, data-dependent terms


@dataclass(frozen=True)
class ObserverDesign:
    """Everything data-independent, precomputed by :func:`design_observer`.

    ``A`` (M, n_x, n_x), ``B`` (M, n_x, n_u), ``K`` (M, n_x), ``P`` (M, n_x, n_x); ``a_row``
    (M, n_x) and ``b_row`` (M, n_u) the first rows of ``A_i``, ``B_i``; ``Q`` (n_x, n_x), ``R``;
    ``soc_index`` the first SoC entry of the state; ``soc_partition`` the SoC column in Z (or
    -1); ``soc_center``, ``soc_weight`` (M,) its centres and ``1/σ²``; ``exo_columns`` the
    regressor columns (of ``x_u`` of the network) that form ``u_aug`` before the increment.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    K: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    R: float
    a_row: np.ndarray
    b_row: np.ndarray
    n_output: int
    soc_index: int
    soc_lags: int
    soc_low: float
    soc_span: float
    soc_partition: int
    soc_center: np.ndarray
    soc_weight: np.ndarray
    exo_columns: np.ndarray
    validity_at: str
    undetectable: tuple[int, ...]
    shift_index: np.ndarray  # the shared rows of A_i as an index: x*(k)[r] = x(k-1)[idx[r]]
    soc_quad: np.ndarray  # (M,): log μ_i's SoC term is soc_quad s² + soc_lin s + soc_const
    soc_lin: np.ndarray
    soc_const: np.ndarray

    @property
    def n_x(self) -> int:
        return self.A.shape[1]


def design_observer(
    model,
    process_noise: float | np.ndarray = 1.0,
    measurement_noise: float = 25000.0,
    validity_at: str = "prior",
) -> ObserverDesign:
    """Augmented local state-space models (eq. 2.34-2.41) and their Kalman gains (2.45-2.46).

    ``process_noise``: ``Q`` as a scalar (``q I``), a diagonal (n_x,) or a matrix; the SoC
    entries of a scalar/diagonal ``Q`` are in (SoC fraction)², the output entries in normalised
    voltage units, as section 3.7.1. ``measurement_noise``: ``R`` in normalised units.
    """
    from scipy.linalg import solve_discrete_are

    net = model.network_
    if validity_at not in ("prior", "previous"):
        raise ValueError(f"validity_at: expected 'prior' or 'previous', got {validity_at!r}")
    terms = {t.column: t for t in net.inputs}
    if SOC_COLUMN not in terms:
        raise ValueError(
            f"the fuzzy observer needs the SoC ({SOC_COLUMN!r}) in the input space Q "
            f"(structures gamma3..gamma5); the model's inputs are {list(terms)}"
        )
    if not measurement_noise > 0.0:
        raise ValueError(f"measurement_noise: expected R > 0, got {measurement_noise}")
    n, theta, m_models = net.output_order, net.theta, net.n_local_models
    slices = net.parameter_slices()
    soc_term = terms[SOC_COLUMN]
    d_s, m_s = soc_term.delay, soc_term.order
    lags = max(1, d_s + m_s)
    n_x = n + lags
    s_low, s_high = net.scalers[SOC_COLUMN]
    span = s_high - s_low
    b_soc = theta[:, slices[SOC_COLUMN]] / span  # b_{s,j} per physical SoC, j = d_s .. d_s+m_s
    # u_aug: the regressor columns of x_u except the SoC lags (bias last), then Δ(k)
    soc_cols = np.arange(slices[SOC_COLUMN].start, slices[SOC_COLUMN].stop) - n
    exo_columns = np.setdiff1d(np.arange(net.n_parameters - n), soc_cols)
    n_u = exo_columns.size + 1
    a_row = np.zeros((m_models, n_x))
    a_row[:, :n] = theta[:, :n]  # a_{1..n,i}, eq. 2.36
    b_row = np.zeros((m_models, n_u))
    b_row[:, :-1] = theta[:, n:][:, exo_columns]  # eq. 2.37
    b_row[:, -2] -= b_soc.sum(axis=1) * s_low  # normalisation of the SoC input, folded in the bias
    for j_rel in range(m_s + 1):
        j = d_s + j_rel  # the lag soc(k - j)
        if j == 0:  # soc(k) = s(k-1) + Δ(k)
            a_row[:, n] += b_soc[:, j_rel]
            b_row[:, -1] += b_soc[:, j_rel]
        else:
            a_row[:, n + j - 1] += b_soc[:, j_rel]
    shared = np.zeros((n_x, n_x))
    shared[1:n, : n - 1] = np.eye(n - 1)  # output shift
    shared[n, n] = 1.0  # integrator, eq. 2.33
    shared[n + 1 :, n : n_x - 1] = np.eye(lags - 1)  # SoC lags
    A = np.repeat(shared[None], m_models, axis=0)
    A[:, 0, :] = a_row
    B = np.zeros((m_models, n_x, n_u))
    B[:, 0, :] = b_row
    B[:, n, -1] = 1.0  # t_s/Q_c of eq. 2.37 (Δ already holds it)
    C = np.zeros(n_x)
    C[0] = 1.0  # eq. 2.41
    Q = _process_noise(process_noise, n_x)
    R = float(measurement_noise)
    K = np.zeros((m_models, n_x))
    P = np.zeros((m_models, n_x, n_x))
    undetectable = []
    for i in range(m_models):
        try:
            P_i = solve_discrete_are(A[i].T, C[:, None], Q, np.array([[R]]))  # eq. 2.46
        except (np.linalg.LinAlgError, ValueError):
            undetectable.append(i)  # SoC mode unobservable in this local model: no correction
            continue
        P[i] = P_i
        K[i] = A[i] @ P_i @ C / (C @ P_i @ C + R)  # eq. 2.45
    if SOC_COLUMN in net.partition_columns:
        soc_partition = net.partition_columns.index(SOC_COLUMN)
        centers, sigmas = centers_and_sigmas(net.lower, net.upper, net.k_sigma)
        soc_center, soc_weight = centers[:, soc_partition], 1.0 / sigmas[:, soc_partition] ** 2
    else:
        soc_partition, soc_center, soc_weight = -1, np.zeros(m_models), np.zeros(m_models)
    # -½ w (z - c)², z = (s - s_lo)/span, expanded in the physical SoC s (eq. 2.5)
    c_phys = s_low + span * soc_center
    w_phys = soc_weight / span**2
    return ObserverDesign(
        A=A, B=B, C=C, K=K, P=P, Q=Q, R=R, a_row=a_row, b_row=b_row, n_output=n,
        soc_index=n, soc_lags=lags, soc_low=s_low, soc_span=span,
        soc_partition=soc_partition, soc_center=soc_center, soc_weight=soc_weight,
        exo_columns=exo_columns, validity_at=validity_at, undetectable=tuple(undetectable),
        shift_index=np.r_[0, np.arange(n - 1), n, np.arange(n, n_x - 1)], soc_quad=-0.5 * w_phys,
        soc_lin=w_phys * c_phys, soc_const=-0.5 * w_phys * c_phys**2,
    )  # fmt: skip


def observer_step(
    design: ObserverDesign,
    x: np.ndarray,
    y: float,
    delta: float,
    log_terms: np.ndarray,
    blend_terms: np.ndarray,
    soc_for_validity: float,
    correct: bool = True,
) -> tuple[np.ndarray, float]:
    """One filter step (eq. 2.42-2.44): ``x̂(k-1) -> (x̂(k), ŷ(k))``, pure.

    ``y``: measured normalised voltage; ``delta``: ``Δ(k)``; ``soc_for_validity``: the
    physical SoC at which ``Φ`` is evaluated. The sample's precomputed terms
    (:meth:`FuzzySocObserver.step_terms`): ``log_terms`` (3, M), the rows ``[c_i, q_i, l_i]``
    of ``log μ_i = c_i + q_i s² + l_i s`` (eq. 2.5); ``blend_terms`` (M, 2 n_x + 2), the rows
    ``[a_row_i, K_i, 1, g_i]`` with ``g_i`` the first row of ``B_i u_aug(k)``. One product
    ``μ @ blend_terms`` gives ``Σ μ_i a_row_i``, ``Σ μ_i K_i``, ``Σ μ_i``, ``Σ μ_i g_i``; the
    validities ``Φ_i = μ_i / Σ μ`` (eq. 2.4) are never formed.
    """
    s = soc_for_validity
    log_mu = np.array((1.0, s * s, s)) @ log_terms  # eq. 2.5
    mu = np.exp(log_mu)
    blend = mu @ blend_terms
    n_x = x.shape[0]
    total = blend[2 * n_x]
    if not total > 1e-200:  # far outside every partition: shift before normalising
        blend = np.exp(log_mu - log_mu.max()) @ blend_terms
        total = blend[2 * n_x]
    y_hat = float(blend[:n_x] @ x + blend[2 * n_x + 1]) / total  # eq. 2.43-2.44: Σ Φ_i C x*_i
    x_prior = x[design.shift_index]  # Σ Φ_i x*_i: the shared rows; the first row is ŷ
    x_prior[0] = y_hat
    x_prior[design.soc_index] += delta  # eq. 2.33
    if not correct or not math.isfinite(y_hat):
        return x_prior, y_hat
    return x_prior + blend[n_x : 2 * n_x] * ((y - y_hat) / total), y_hat  # eq. 2.42


class FuzzySocObserver:
    """The fuzzy SoC observer on a fitted LMN cell model (thin wrapper around the pure step).

    Parameters
    ----------
    model
        A fitted :class:`~nrmm.battery.models.cell.LmnCellModel` with the SoC in its input space.
    process_noise, measurement_noise, validity_at
        See :func:`design_observer` (defaults: section 3.7.1, ``R = 25000``).
    voltage_margin
        A voltage further than this fraction of the training range outside it is implausible.
    """

    def __init__(
        self,
        model,
        process_noise: float | np.ndarray = 1.0,
        measurement_noise: float = 25000.0,
        validity_at: str = "prior",
        voltage_margin: float = 0.25,
    ) -> None:
        self.model = model
        self.design = design_observer(model, process_noise, measurement_noise, validity_at)
        self.voltage_margin = float(voltage_margin)

    def estimate(self, table: pd.DataFrame, soc_init: float, correct: bool = True) -> SocTrajectory:
        """Estimate the SoC for every row of a measurement table, from ``soc_init``.

        ``correct=False`` runs the augmented model without correction (the free run).
        """
        net, d = self.model.network_, self.design
        frame, keep, flags = self._prepare(table, soc_init)
        lag = net.max_lag
        if len(frame) <= lag:
            raise ValueError(f"expected more than {lag} usable samples, got {len(frame)}")
        y_meas = net.normalise(OUTPUT_COLUMN, frame[OUTPUT_COLUMN].to_numpy(float))
        y_ok = (flags[keep] & FLAG_VOLTAGE_IMPLAUSIBLE) == 0
        steps = coulomb_soc(
            frame["time_s"].to_numpy(float), frame["current_A"].to_numpy(float),
            self.model.capacity_Ah_, 0.0,
            coulombic_efficiency=self.model.coulombic_efficiency,
        )  # fmt: skip
        delta = np.diff(steps, prepend=0.0)
        x = self._initial_state(y_meas, delta, soc_init)
        n_rows = len(frame)
        soc = np.empty(n_rows)
        y_hat = np.empty(n_rows)
        soc[:lag] = soc_init + np.cumsum(delta[:lag])
        y_hat[:lag] = y_meas[:lag]
        x_u_all = net.exogenous_regressors(frame)  # (N - lag, p - n): u_aug without Δ
        z_all = net.partition_matrix(frame)
        s = d.soc_index
        previous = d.validity_at == "previous"
        for start in range(0, n_rows - lag, CHUNK):
            stop = min(start + CHUNK, n_rows - lag)
            rows = np.arange(lag + start, lag + stop)
            log_terms, blend_terms = self.step_terms(
                x_u_all[start:stop], delta[rows], z_all[rows - 1 if previous else rows]
            )
            ok = (y_ok[rows] & correct).tolist()
            d_k, y_k = delta[rows].tolist(), y_meas[rows].tolist()
            soc_c, yh_c = soc[lag + start : lag + stop], y_hat[lag + start : lag + stop]
            for j in range(stop - start):
                soc_v = x[s] if previous else x[s] + d_k[j]
                x_new, yh = observer_step(
                    d, x, y_k[j], d_k[j], log_terms[j], blend_terms[j], soc_v, ok[j]
                )
                if math.isfinite(yh):  # never NaN: a non-finite step keeps the state
                    x = x_new
                else:
                    yh = float(x[0])
                soc_c[j], yh_c[j] = x[s], yh
        internal = _expand(soc, keep)
        out_flags = flags.copy()
        out_flags[(internal < 0.0) | (internal > 1.0)] |= FLAG_SOC_OUTSIDE
        return SocTrajectory(
            time_s=table["time_s"].to_numpy(float),
            soc=np.clip(internal, 0.0, 1.0),
            soc_internal=internal,
            voltage_hat_V=net.denormalise_output(_expand(y_hat, keep)),
            flags=out_flags,
        )

    # -- helpers ---------------------------------------------------------------------------
    def _initial_state(self, y_meas: np.ndarray, delta: np.ndarray, soc_init: float) -> np.ndarray:
        net, d = self.model.network_, self.design
        lag, n = net.max_lag, d.n_output
        x = np.empty(d.n_x)
        x[:n] = y_meas[lag - 1 :: -1][:n]  # y(lag-1) ... y(lag-n)
        s_hist = soc_init + np.cumsum(delta[:lag])  # s(0) .. s(lag-1)
        for r in range(d.soc_lags):
            x[d.soc_index + r] = s_hist[lag - 1 - r] if lag - 1 - r >= 0 else soc_init
        return x

    def step_terms(
        self, x_u: np.ndarray, delta: np.ndarray, z: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The data-dependent terms of :func:`observer_step` for a block of samples.

        ``x_u`` (N, p - n) the network's exogenous regressors, ``delta`` (N,) the SoC
        increments, ``z`` (N, φ) the normalised partition points (the SoC column is ignored).
        Returns ``log_terms`` (N, 3, M) and ``blend_terms`` (N, M, 2 n_x + 2).
        """
        d = self.design
        n_samples, m_models, n_x = x_u.shape[0], d.a_row.shape[0], d.n_x
        g = x_u[:, d.exo_columns] @ d.b_row[:, :-1].T + delta[:, None] * d.b_row[:, -1]
        log_terms = np.empty((n_samples, 3, m_models))
        log_terms[:, 0] = self.log_memberships_exo(z)
        log_terms[:, 1] = d.soc_quad
        log_terms[:, 2] = d.soc_lin
        blend_terms = np.empty((n_samples, m_models, 2 * n_x + 2))
        blend_terms[:, :, :n_x] = d.a_row
        blend_terms[:, :, n_x : 2 * n_x] = d.K
        blend_terms[:, :, 2 * n_x] = 1.0
        blend_terms[:, :, 2 * n_x + 1] = g
        return log_terms, blend_terms

    def log_memberships_exo(self, z: np.ndarray) -> np.ndarray:
        """Per sample, the log-memberships without the SoC's ``s`` terms, (N, M) (eq. 2.5)."""
        net, d = self.model.network_, self.design
        centers, sigmas = centers_and_sigmas(net.lower, net.upper, net.k_sigma)
        w = 1.0 / sigmas**2
        out = np.zeros((z.shape[0], centers.shape[0])) + d.soc_const
        for j in range(centers.shape[1]):
            if j != d.soc_partition:
                out -= 0.5 * w[:, j] * (z[:, j : j + 1] - centers[:, j]) ** 2  # eq. 2.5
        return out

    def _prepare(self, table: pd.DataFrame, soc_init: float):
        """Sanitised feature frame (repeated samples removed), the kept mask, per-row flags."""
        net, model = self.model.network_, self.model
        if not isinstance(table, pd.DataFrame):
            raise TypeError(f"expected a pandas DataFrame, got {type(table).__name__}")
        used = set(net.partition_columns) | {t.column for t in net.inputs}
        needed = {"time_s", "current_A", OUTPUT_COLUMN} | (used & {"temperature_degC"})
        missing = sorted(needed - set(table.columns))
        if missing:
            raise ValueError(f"expected column(s) {missing}; the table has {list(table.columns)}")
        if not np.isfinite(soc_init):
            raise ValueError(f"soc_init: expected a finite SoC, got {soc_init}")
        t = table["time_s"].to_numpy(float)
        if not np.isfinite(t).all():
            raise ValueError("time_s: expected finite times")
        flags = np.zeros(len(table), dtype=np.int64)
        step = np.diff(t, prepend=-np.inf)
        keep = step > 0.0
        irregular = (step > 1.5 * net.dt_s) & np.isfinite(step)
        flags[~keep | irregular] |= FLAG_TIME_IRREGULAR
        frame = table.loc[keep].reset_index(drop=True).copy()
        i = frame["current_A"].to_numpy(float)
        bad_i = ~np.isfinite(i)
        frame["current_A"] = np.where(bad_i, 0.0, i)
        v = frame[OUTPUT_COLUMN].to_numpy(float)
        low, high = net.scalers[OUTPUT_COLUMN]
        margin = self.voltage_margin * (high - low)
        bad_v = ~np.isfinite(v) | (v < low - margin) | (v > high + margin)
        frame[OUTPUT_COLUMN] = (
            pd.Series(np.where(bad_v, np.nan, v))
            .ffill()
            .bfill()
            .fillna(0.5 * (low + high))
            .to_numpy()
        )
        if "temperature_degC" in frame.columns:
            frame["temperature_degC"] = frame["temperature_degC"].ffill().bfill()
            if frame["temperature_degC"].isna().any():
                raise ValueError("temperature_degC: expected at least one finite temperature")
        kept = np.flatnonzero(keep)
        flags[kept[bad_i]] |= FLAG_CURRENT_MISSING
        flags[kept[bad_v]] |= FLAG_VOLTAGE_IMPLAUSIBLE
        features = add_features(
            frame, dt_s=net.dt_s, capacity_Ah=model.capacity_Ah_, soc_start=float(soc_init),
            relaxation_time_constant_s=model.relaxation_time_constant_s_,
            zero_current_A=model.structure_.zero_current_A,
            hysteresis_start=float(table.attrs.get("hysteresis_start", -1.0)),
            coulombic_efficiency=model.coulombic_efficiency,
            lowpass_time_constants_s=model.structure_.lowpass_time_constants_s,
        )  # fmt: skip
        return features, keep, flags


def _expand(values: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Values of the kept rows spread over all rows (a skipped row repeats the previous one)."""
    index = np.maximum(np.cumsum(keep) - 1, 0)
    return values[index]


def _process_noise(process_noise: float | np.ndarray, n_x: int) -> np.ndarray:
    q = np.asarray(process_noise, float)
    if q.ndim == 0:
        Q = float(q) * np.eye(n_x)
    elif q.shape == (n_x,):
        Q = np.diag(q)
    elif q.shape == (n_x, n_x):
        Q = q.copy()
    else:
        raise ValueError(
            f"process_noise: expected a scalar, ({n_x},) or ({n_x}, {n_x}), got shape {q.shape}"
        )
    if not np.isfinite(Q).all() or np.any(np.linalg.eigvalsh(0.5 * (Q + Q.T)) < 0.0):
        raise ValueError("process_noise: expected a finite, positive semidefinite Q")
    return Q
