r"""The data-independent part of the fuzzy SoC observer (section 2.6.2): local state-space
models of the LMN, the process noise and the local Kalman gains.

**Augmented state** (eq. 2.34, indexed so that ``x(k)`` holds everything known after sample k):

.. math::
    x(k) = [\,y(k) \dots y(k-n+1)\;\; s(k) \dots s(k-L+1)\,]^T

with ``y`` the *normalised* voltage of the LMN and ``s`` the *physical* SoC (0..1). The SoC
input of the network (order ``m_s``, dead time ``d_s``) is normalised inside the matrices: its
parameters ``b_{s,j}`` are divided by the SoC span and the offset ``-Σ_j b_{s,j} s_{lo}/span``
is folded into the bias (the dissertation's "additional term" for a normalised integrator). The
integrator row is eq. 2.33, ``s(k) = s(k-1) + Δ(k)``, ``Δ(k) = η t_s I(k) / Q_c`` the last entry
of ``u_aug`` (2.37); the other entries of ``u_aug`` (eq. 2.38) are the network's other
regressors and the constant 1.

* **With output feedback** (``n ≥ 1``, Γ3..Γ5): ``L = max(1, d_s + m_s)``; only the first row
  of ``A_i``/``B_i`` differs between local models (eq. 2.36-2.37) and ``C = [1 0 … 0]``
  (eq. 2.41): the output is a state.
* **Without output feedback** (``n = 0``, the Panasonic preset): the state is the SoC and its
  lags only, ``L = d_s + m_s + 1``, ``A`` is the shared integrator/shift and the output
  equation is local, ``y(k) = Σ Φ_i (C_i x(k) + D_i u(k))`` with ``C_i = b_{s,i}/span`` at the
  SoC lags: the local OCV slope. The low-passed currents are exogenous inputs in ``D_i u``.
* **An OCV curve in Q in place of the SoC** (:data:`~nrmm.battery.models.features.OCV_COLUMN`,
  the ``panasonic18650pf`` preset; ``n = 0`` only, a network with output feedback is
  refused): the state is the SoC and its lags as for ``n = 0`` (``L`` the largest ``d + m + 1``
  of the SoC and curve terms), and the output equation is nonlinear in it,
  ``y(k) = Σ Φ_i (Σ_j b_{ocv,ij} g(s(k-j)) + D_i u(k))``: ``g(s) = (OCV(s) - low)/(high - low)``
  the curve in the network's normalised units of that column, ``b_{ocv,ij}`` the local
  coefficients of the term (:attr:`ObserverDesign.ocv_coef`). What is exact and what is not:

  - the **prediction** evaluates ``g`` exactly at the a-priori SoC (the uncorrected observer
    is the network's free run);
  - the **online row** (covariance propagation, start-up gain) is ``b_{ocv,i} g'(ŝ)`` at the
    a-priori estimate, the extended Kalman filter's linearisation; the iterated start-up
    update relinearises it at every iterate;
  - the **fixed local gains** (the DARE, one row per local model) use
    ``C_i = b_{ocv,i} g'(s_i)`` at the local model's SoC centre ``s_i`` (the centre of its
    partition in the SoC, in SoC fraction; the middle of the curve without the SoC in Z): a
    local gain does not follow the curve's slope within its partition, only the blending of
    the gains does;
  - the validities' and the knee terms' own SoC derivatives are left out of every row.

  An SoC term next to the curve adds its affine row (:attr:`ObserverDesign.C_linear`) to
  both. The curve is piecewise linear between its points and held beyond them (``np.interp``,
  as the network's feature); its slope ``g'(s)`` is that of the segment ``[s_j, s_{j+1})``
  holding ``s`` (at a breakpoint the one to its right) and, beyond the curve's ends, of the end
  segment: the held curve is flat there, but a flat row would leave an estimate outside the
  curve uncorrectable (:func:`ocv_slopes` here,
  :func:`~nrmm.battery.estimation.fuzzy_kernel.ocv_value_slope` in the kernel).

In every case the one-step output is ``ŷ(k) = Σ Φ_i (a_i x̂(k-1) + b_i u_aug(k))`` with
``a_i = C_i A_i`` and ``b_i = C_i B_i`` (:attr:`ObserverDesign.a_row`, ``b_row``), plus the
curve's term ``Σ_j b_{ocv,ij} g(x⁻_j)`` at the a-priori state ``x⁻`` with an OCV curve (then
``a_i``, ``b_i`` hold the SoC term's part only, zero without one).

**Gains** (eq. 2.45-2.46): ``K_i = A_i P_i C_iᵀ (C_i P_i C_iᵀ + R)⁻¹`` with ``P_i`` the DARE
solution of local model ``i`` (:func:`scipy.linalg.solve_discrete_are`). With ``Q = q I`` and
``n = 0`` the SoC gain is ``sign(C_i) √(q/R)`` for small ``q``: the same for every local model,
so the validity blending changes nothing. A **structured process noise**
(:class:`ProcessNoise`) separates the SoC entry (``soc``, SoC fraction² per sample) from the
output entries (``output``, normalised voltage² per sample) and may scale the SoC entry with
the local OCV slope: ``Q_i[s, s] = soc · (|g_i| / median |g|)^p`` (``slope_exponent`` ``p``):
with ``p = 2`` the local SoC gain is proportional to the local slope, so flat stretches of the
OCV, where a voltage error says little about the SoC, correct little.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nrmm.battery.models.features import OCV_COLUMN, SOC_COLUMN, ocv_curve_slope
from nrmm.battery.models.lmn import OUTPUT_COLUMN
from nrmm.battery.models.validity import centers_and_sigmas

__all__ = [
    "GAIN_BLENDINGS",
    "ObserverDesign",
    "ProcessNoise",
    "design_observer",
    "local_slopes",
    "normalised_curve",
    "ocv_slopes",
    "soc_centers",
]

GAIN_BLENDINGS = ("validity", "mean")


@dataclass(frozen=True)
class ProcessNoise:
    """Process noise that separates the SoC state from the output states.

    ``soc``: variance of the SoC random walk per sample (SoC fraction²); ``output``: of each
    output state per sample (normalised voltage², only for ``n ≥ 1``); ``slope_exponent``: the
    SoC entry of local model ``i`` is ``soc · (|g_i| / median |g|)^slope_exponent`` with ``g_i``
    its static OCV slope (:func:`local_slopes`).
    """

    soc: float
    output: float = 0.0
    slope_exponent: float = 0.0

    def __post_init__(self) -> None:
        values = (self.soc, self.output, self.slope_exponent)
        if not all(np.isfinite(values)) or not self.soc > 0.0 or self.output < 0.0:
            raise ValueError(
                f"ProcessNoise: expected soc > 0, output >= 0 and a finite slope_exponent, "
                f"got {self.soc}, {self.output}, {self.slope_exponent}"
            )


@dataclass(frozen=True)
class ObserverDesign:
    """Everything data-independent, precomputed by :func:`design_observer`.

    ``A`` (M, n_x, n_x), ``B`` (M, n_x, n_u), ``C`` (M, n_x) the local output rows, ``K``
    (M, n_x), ``P`` (M, n_x, n_x) the DARE solutions, ``Q`` (M, n_x, n_x), ``R``; ``a_row``
    (M, n_x) and ``b_row`` (M, n_u) the one-step output rows ``C_i A_i``, ``C_i B_i``;
    ``shared_A`` the rows of ``A`` all local models share (the first is replaced by the blended
    ``a_row`` when ``n ≥ 1``); ``soc_index`` the first SoC entry of the state; ``exo_columns``
    the regressor columns (of ``x_u`` of the network) that form ``u_aug`` before ``Δ``;
    ``slopes`` the local OCV slopes (normalised voltage per SoC fraction).

    With an OCV curve in Q (``ocv_in_q``): ``C`` the rows the gains are designed with, at the
    SoC centres ``soc_centers`` (M,); ``C_linear`` (M, n_x) the part of the output row linear
    in the state (the SoC term's, zero without one; equal to ``C`` without a curve);
    ``ocv_coef`` (M, n_x) the curve term's coefficient at each SoC lag; ``ocv_soc``,
    ``ocv_norm`` the curve's SoC points and normalised voltages (a flat dummy without a curve).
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
    shared_A: np.ndarray
    n_output: int
    soc_index: int
    soc_lags: int
    soc_low: float
    soc_span: float
    exo_columns: np.ndarray
    validity_at: str
    gain_blending: str
    undetectable: tuple[int, ...]
    slopes: np.ndarray
    centers: np.ndarray  # (M, φ) partition centres, normalised
    inv_sigma2: np.ndarray  # (M, φ) 1/σ²
    C_linear: np.ndarray
    ocv_coef: np.ndarray
    ocv_soc: np.ndarray
    ocv_norm: np.ndarray
    soc_centers: np.ndarray
    ocv_in_q: bool

    @property
    def n_x(self) -> int:
        return self.A.shape[1]


def local_slopes(model) -> np.ndarray:
    """Static OCV slope of each local model, normalised voltage per SoC fraction, (M,).

    ``Σ_j b_{s,ij} / (span (1 − Σ_j a_ij))``: the steady-state change of the local model's
    output per unit SoC (for ``n = 0`` the denominator is 1). With an OCV curve in Q its term
    adds ``Σ_j b_{ocv,ij} g'(s_i)``, the curve's slope at the local model's SoC centre
    (:func:`soc_centers`): the row the local gains are designed with.
    """
    net = model.network_
    slices = net.parameter_slices()
    parts = []
    if SOC_COLUMN in slices:
        low, high = net.scalers[SOC_COLUMN]
        parts.append(net.theta[:, slices[SOC_COLUMN]].sum(axis=1) / (high - low))
    if OCV_COLUMN in slices:
        points, values = normalised_curve(model)
        slope = ocv_slopes(soc_centers(model), points, values)
        parts.append(net.theta[:, slices[OCV_COLUMN]].sum(axis=1) * slope)
    if not parts:
        raise ValueError(_missing_soc_message(net))
    b = parts[0] if len(parts) == 1 else parts[0] + parts[1]
    a = net.theta[:, : net.output_order].sum(axis=1)
    return b / np.maximum(1.0 - a, 1e-6)


def soc_centers(model) -> np.ndarray:
    """Each local model's SoC centre (fraction), (M,): the centre of its partition in the SoC,
    from the normalised partition coordinates with the network's SoC range; without the SoC in
    Z the middle of the OCV curve (of the unit range without a curve)."""
    net = model.network_
    if SOC_COLUMN in net.partition_columns:
        centers, _ = centers_and_sigmas(net.lower, net.upper, net.k_sigma)
        low, high = net.scalers[SOC_COLUMN]
        return low + (high - low) * centers[:, net.partition_columns.index(SOC_COLUMN)]
    curve = model.structure_.ocv_curve
    middle = 0.5 if curve is None else 0.5 * (curve[0][0] + curve[0][-1])
    return np.full(net.n_local_models, middle)


def ocv_slopes(soc: np.ndarray, points: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``g'(soc)`` of the piecewise-linear curve ``(points, values)`` for an array of SoC: the
    slope of the segment holding each (the rule of the module notes)."""
    return ocv_curve_slope(soc, (points, values))


def normalised_curve(model) -> tuple[np.ndarray, np.ndarray]:
    """The SoC points of the model's OCV curve and its voltages in the network's normalised
    units of :data:`~nrmm.battery.models.features.OCV_COLUMN`."""
    curve = model.structure_.ocv_curve
    if curve is None:
        raise ValueError(f"{OCV_COLUMN} is in Q but the model's structure has no ocv_curve")
    low, high = model.network_.scalers[OCV_COLUMN]
    points = np.ascontiguousarray(curve[0], float)
    return points, np.ascontiguousarray((np.asarray(curve[1], float) - low) / (high - low))


def _missing_soc_message(net) -> str:
    return (
        f"the fuzzy observer needs the SoC ({SOC_COLUMN!r}) or an OCV curve at the SoC "
        f"({OCV_COLUMN!r}) in the input space Q (structures gamma3..gamma5, panasonic18650pf, "
        f"panasonic18650pf-soc); the model's inputs are {[t.column for t in net.inputs]}"
    )


def design_observer(
    model,
    process_noise: float | np.ndarray | ProcessNoise = 1.0,
    measurement_noise: float = 25000.0,
    validity_at: str = "prior",
    gain_blending: str = "validity",
) -> ObserverDesign:
    """Local state-space models (eq. 2.34-2.41) and their Kalman gains (2.45-2.46).

    ``process_noise``: ``Q`` as a scalar (``q I``), a diagonal (n_x,), a matrix, or a
    :class:`ProcessNoise`; the SoC entries are in (SoC fraction)², the output entries in
    normalised voltage units, as section 3.7.1. ``measurement_noise``: ``R`` in normalised
    units. ``gain_blending``: ``validity`` blends the local gains with the validities (eq.
    2.42); ``mean`` gives every local model the mean gain (the ablation of the blending).
    """
    net = model.network_
    if validity_at not in ("prior", "previous"):
        raise ValueError(f"validity_at: expected 'prior' or 'previous', got {validity_at!r}")
    if gain_blending not in GAIN_BLENDINGS:
        raise ValueError(f"gain_blending: expected one of {GAIN_BLENDINGS}, got {gain_blending!r}")
    terms = {t.column: t for t in net.inputs}
    has_soc, has_ocv = SOC_COLUMN in terms, OCV_COLUMN in terms
    if not (has_soc or has_ocv):
        raise ValueError(_missing_soc_message(net))
    n, theta, m_models = net.output_order, net.theta, net.n_local_models
    if has_ocv and n >= 1:
        raise ValueError(
            f"the fuzzy observer runs an OCV curve in Q ({OCV_COLUMN!r}) only on a network "
            f"without output feedback (output_order 0); the model has output_order {n}"
        )
    if OCV_COLUMN in net.partition_columns:
        raise ValueError(
            f"the fuzzy observer cannot partition by the OCV curve ({OCV_COLUMN!r} in Z); "
            f"the model's partition space is {list(net.partition_columns)}"
        )
    if not measurement_noise > 0.0:
        raise ValueError(f"measurement_noise: expected R > 0, got {measurement_noise}")
    slices = net.parameter_slices()
    soc_terms = [terms[c] for c in (SOC_COLUMN, OCV_COLUMN) if c in terms]
    d_s, m_s = (terms[SOC_COLUMN].delay, terms[SOC_COLUMN].order) if has_soc else (0, -1)
    if n >= 1:
        lags = max(1, d_s + m_s)
    else:
        lags = max(t.delay + t.order + 1 for t in soc_terms)
    n_x = n + lags
    s_low, s_high = net.scalers.get(SOC_COLUMN, (0.0, 1.0))  # the unit range: SoC nowhere
    span = s_high - s_low
    b_soc = theta[:, slices[SOC_COLUMN]] / span if has_soc else np.zeros((m_models, 0))
    soc_cols = np.concatenate([
        np.arange(slices[c].start, slices[c].stop) - n for c in (SOC_COLUMN, OCV_COLUMN)
        if c in terms
    ])  # fmt: skip
    exo_columns = np.setdiff1d(np.arange(net.n_parameters - n), soc_cols)
    n_u = exo_columns.size + 1
    shared = _shared_transition(n, lags)
    b_row = np.zeros((m_models, n_u))
    b_row[:, :-1] = theta[:, n:][:, exo_columns]  # eq. 2.37
    b_row[:, -2] -= b_soc.sum(axis=1) * s_low  # normalisation of the SoC input, in the bias
    C = np.zeros((m_models, n_x))
    ocv_coef = np.zeros((m_models, n_x))
    if n >= 1:
        a_row = np.zeros((m_models, n_x))
        a_row[:, :n] = theta[:, :n]  # a_{1..n,i}, eq. 2.36
        for j_rel in range(m_s + 1):
            j = d_s + j_rel  # the lag soc(k - j)
            if j == 0:  # soc(k) = s(k-1) + Δ(k)
                a_row[:, n] += b_soc[:, j_rel]
                b_row[:, -1] += b_soc[:, j_rel]
            else:
                a_row[:, n + j - 1] += b_soc[:, j_rel]
        C[:, 0] = 1.0  # eq. 2.41
    else:
        C[:, d_s : d_s + m_s + 1] = b_soc  # y = C_i x(k) + D_i u(k)
        a_row = C @ shared
        b_row[:, -1] = C[:, 0]  # Δ(k) enters s(k) only
        if has_ocv:  # y = Σ_j b_{ocv,ij} g(s(k-j)) + C_i x(k) + D_i u(k)
            d_o, m_o = terms[OCV_COLUMN].delay, terms[OCV_COLUMN].order
            ocv_coef[:, d_o : d_o + m_o + 1] = theta[:, slices[OCV_COLUMN]]
    A = np.repeat(shared[None], m_models, axis=0)
    B = np.zeros((m_models, n_x, n_u))
    B[:, n, -1] = 1.0  # t_s/Q_c of eq. 2.37 (Δ already holds it)
    if n >= 1:
        A[:, 0, :] = a_row
        B[:, 0, :] = b_row
    centres = soc_centers(model)
    if has_ocv:
        ocv_soc, ocv_norm = normalised_curve(model)
        C_gain = C + ocv_coef * ocv_slopes(centres, ocv_soc, ocv_norm)[:, None]
    else:
        ocv_soc, ocv_norm = np.array([0.0, 1.0]), np.zeros(2)  # unused by the kernel
        C_gain = C
    slopes = local_slopes(model)
    Q = _local_process_noise(process_noise, n, n_x, slopes)
    R = float(measurement_noise)
    K, P, undetectable = _local_gains(A, C_gain, Q, R)
    if gain_blending == "mean":
        K = np.repeat(K.mean(axis=0, keepdims=True), m_models, axis=0)
    centers, sigmas = centers_and_sigmas(net.lower, net.upper, net.k_sigma)
    return ObserverDesign(
        A=A, B=B, C=C_gain, K=K, P=P, Q=Q, R=R, a_row=a_row, b_row=b_row, shared_A=shared,
        n_output=n, soc_index=n, soc_lags=lags, soc_low=s_low, soc_span=span,
        exo_columns=exo_columns, validity_at=validity_at, gain_blending=gain_blending,
        undetectable=undetectable, slopes=slopes, centers=centers, inv_sigma2=1.0 / sigmas**2,
        C_linear=C, ocv_coef=ocv_coef, ocv_soc=ocv_soc, ocv_norm=ocv_norm, soc_centers=centres,
        ocv_in_q=has_ocv,
    )  # fmt: skip


def measurement_noise_from_volts(model, sigma_V: float) -> float:
    """``R`` in the observer's normalised units for a voltage error of ``sigma_V`` volts."""
    low, high = model.network_.scalers[OUTPUT_COLUMN]
    if not sigma_V > 0.0:
        raise ValueError(f"sigma_V: expected a positive voltage error, got {sigma_V}")
    return (float(sigma_V) / (high - low)) ** 2


def _shared_transition(n: int, lags: int) -> np.ndarray:
    """The rows every local model shares: output shift, integrator (eq. 2.33), SoC lags."""
    n_x = n + lags
    shared = np.zeros((n_x, n_x))
    if n >= 1:
        shared[1:n, : n - 1] = np.eye(n - 1)  # output shift (row 0 is local)
    shared[n, n] = 1.0  # integrator
    shared[n + 1 :, n : n_x - 1] = np.eye(lags - 1)  # SoC lags
    return shared


def _local_gains(
    A: np.ndarray, C: np.ndarray, Q: np.ndarray, R: float
) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    from scipy.linalg import solve_discrete_are

    m_models, n_x = C.shape
    K, P = np.zeros((m_models, n_x)), np.zeros((m_models, n_x, n_x))
    undetectable = []
    for i in range(m_models):
        try:
            P_i = solve_discrete_are(A[i].T, C[i][:, None], Q[i], np.array([[R]]))  # eq. 2.46
        except (np.linalg.LinAlgError, ValueError):
            undetectable.append(i)  # SoC mode unobservable in this local model: no correction
            continue
        P[i] = P_i
        K[i] = A[i] @ P_i @ C[i] / (C[i] @ P_i @ C[i] + R)  # eq. 2.45
    return K, P, tuple(undetectable)


def _local_process_noise(
    process_noise: float | np.ndarray | ProcessNoise, n: int, n_x: int, slopes: np.ndarray
) -> np.ndarray:
    m_models = slopes.size
    if isinstance(process_noise, ProcessNoise):
        Q = np.zeros((m_models, n_x, n_x))
        Q[:, np.arange(n), np.arange(n)] = process_noise.output
        magnitude = np.abs(slopes)
        reference = float(np.median(magnitude))
        if not reference > 0.0:
            raise ValueError("process_noise: the local OCV slopes are all zero; cannot scale")
        scale = (
            np.maximum(magnitude, 1e-3 * reference) / reference
        ) ** process_noise.slope_exponent
        Q[:, n, n] = process_noise.soc * scale
        return Q
    q = np.asarray(process_noise, float)
    if q.ndim == 0:
        Q1 = float(q) * np.eye(n_x)
    elif q.shape == (n_x,):
        Q1 = np.diag(q)
    elif q.shape == (n_x, n_x):
        Q1 = q.copy()
    else:
        raise ValueError(
            f"process_noise: expected a scalar, ({n_x},), ({n_x}, {n_x}) or a ProcessNoise, "
            f"got shape {q.shape}"
        )
    if not np.isfinite(Q1).all() or np.any(np.linalg.eigvalsh(0.5 * (Q1 + Q1.T)) < 0.0):
        raise ValueError("process_noise: expected a finite, positive semidefinite Q")
    return np.repeat(Q1[None], m_models, axis=0)
