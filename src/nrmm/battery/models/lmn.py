r"""Local model network with ARX local models (eq. 2.1-2.3), at its own sampling interval.

Regressor of eq. 2.1 (``n`` output lags, input ``l`` of order ``m_l`` and dead time ``d_l``
contributing the ``m_l + 1`` lags ``u_l(k-d_l) … u_l(k-d_l-m_l)``, then the bias):

.. math::
    \varphi(k) = [\,y(k-1) \dots y(k-n)\;\; \bar u_1 \dots \bar u_q \;\; 1\,]^T,
    \qquad \hat y(k) = \sum_{i=1}^M \Phi_i(k)\, \varphi^T(k)\, \vartheta_i

Every signal is normalised to 0..1 with the range of the training data (``scalers``); the
partitions live in the normalised partition space. The network carries ``dt_s`` and refuses
tables sampled at another interval (resampling is explicit:
:func:`nrmm.signals.resample_uniform`).

``simulate`` is the free run (the output fed back: how a model is validated and how a BMS runs
it); ``predict`` the series-parallel ``steps_ahead`` prediction from measured outputs. The
partition space holds exogenous signals only, so the validities are known in advance and the
free run is the linear time-varying recursion of :mod:`nrmm.battery.models.recursion`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from nrmm.battery.models.recursion import lmn_free_run
from nrmm.battery.models.validity import centers_and_sigmas, memberships, validity

__all__ = ["InputTerm", "LocalModelNetwork", "check_sampling"]

OUTPUT_COLUMN = "voltage_V"


@dataclass(frozen=True)
class InputTerm:
    """One input of the input space Q: a table column, its order ``m`` and dead time ``d``."""

    column: str
    order: int
    delay: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.column, str) or not self.column:
            raise TypeError(f"InputTerm.column: expected a column name, got {self.column!r}")
        if int(self.order) != self.order or self.order < 0:
            raise ValueError(f"InputTerm.order: expected an integer >= 0, got {self.order!r}")
        if int(self.delay) != self.delay or self.delay < 0:
            raise ValueError(f"InputTerm.delay: expected an integer >= 0, got {self.delay!r}")

    @property
    def max_lag(self) -> int:
        """Largest lag this input reaches back: ``d + m``."""
        return self.delay + self.order


def check_sampling(frame: pd.DataFrame, dt_s: float, rtol: float = 1e-3) -> None:
    """Raise ValueError unless ``frame.time_s`` steps uniformly by ``dt_s`` (within ``rtol``)."""
    if "time_s" not in frame.columns:
        raise ValueError(f"expected a column 'time_s', found {list(frame.columns)}")
    steps = np.diff(frame["time_s"].to_numpy(float))
    bad = np.flatnonzero(np.abs(steps - dt_s) > rtol * dt_s)
    if bad.size:
        k = int(bad[0])
        raise ValueError(
            f"the model runs at dt_s = {dt_s:g} s; the table steps by {steps[k]:g} s at row "
            f"{k + 1} ({bad.size} such step(s)); resample it explicitly "
            "(nrmm.signals.resample_uniform) and split it at gaps (nrmm.signals.split_at_gaps)"
        )


class LocalModelNetwork:
    """A fitted LMN (built by :class:`nrmm.battery.models.lolimot.Lolimot` or loaded from JSON).

    Parameters
    ----------
    inputs
        The input space Q, in regressor order.
    partition_columns
        The partition space Z (exogenous columns only; not the output).
    k_sigma
        Sharpness factor per partition dimension (eq. 2.6), shape (φ,).
    output_order
        ``n``: output lags in the regressor.
    scalers
        ``{column: (low, high)}`` for the output, every input and every partition column.
    lower, upper
        Partition bounds in the normalised partition space, shape (M, φ).
    theta
        Local parameter vectors ``ϑ_i`` (eq. 2.2), shape (M, p), in regressor order.
    dt_s
        Sampling interval of the model.
    """

    def __init__(
        self,
        inputs: Sequence[InputTerm],
        partition_columns: Sequence[str],
        k_sigma: Sequence[float] | np.ndarray,
        output_order: int,
        scalers: dict[str, tuple[float, float]],
        lower: np.ndarray,
        upper: np.ndarray,
        theta: np.ndarray,
        dt_s: float,
    ) -> None:
        self.inputs = tuple(inputs)
        self.partition_columns = tuple(partition_columns)
        self.k_sigma = np.asarray(k_sigma, float)
        self.output_order = int(output_order)
        self.scalers = {str(k): (float(v[0]), float(v[1])) for k, v in scalers.items()}
        self.lower = np.atleast_2d(np.asarray(lower, float))
        self.upper = np.atleast_2d(np.asarray(upper, float))
        self.theta = np.atleast_2d(np.asarray(theta, float))
        self.dt_s = float(dt_s)
        self._check()

    # -- structure -------------------------------------------------------------------------
    @property
    def n_local_models(self) -> int:
        """``M``."""
        return self.theta.shape[0]

    @property
    def n_parameters(self) -> int:
        """``p``: length of the regressor (eq. 2.1)."""
        return self.output_order + sum(t.order + 1 for t in self.inputs) + 1

    @property
    def max_lag(self) -> int:
        """Samples needed before the first output that can be computed."""
        return max([self.output_order, *[t.max_lag for t in self.inputs]])

    def parameter_slices(self) -> dict[str, slice]:
        """Where each term sits in ``ϑ``: ``"output"``, each input column, ``"bias"``."""
        out = {"output": slice(0, self.output_order)}
        pos = self.output_order
        for term in self.inputs:
            out[term.column] = slice(pos, pos + term.order + 1)
            pos += term.order + 1
        out["bias"] = slice(pos, pos + 1)
        return out

    def regressor_names(self) -> list[str]:
        """A name per regressor column, e.g. ``voltage_V(k-1)``, ``current_A(k-2)``, ``bias``."""
        names = [f"{OUTPUT_COLUMN}(k-{j})" for j in range(1, self.output_order + 1)]
        for term in self.inputs:
            for j in range(term.delay, term.delay + term.order + 1):
                names.append(f"{term.column}(k-{j})" if j else f"{term.column}(k)")
        return [*names, "bias"]

    def output_coefficient_l1(self) -> np.ndarray:
        """``Σ_j |a_ij|`` of each local model, shape (M,).

        Below 1 for every local model, the blended free run is stable for any validities: the
        blended coefficients are a convex combination, so ``Σ_j |a_j(k)|`` is below the same
        bound at every sample and the recursion contracts (:mod:`nrmm.battery.models.stability`).
        """
        return np.abs(self.theta[:, : self.output_order]).sum(axis=1)

    def local_spectral_radii(self) -> np.ndarray:
        """Largest pole magnitude of each local model's output recursion, shape (M,).

        Local model i runs ``y(k) = Σ_j a_ij y(k-j) + …`` (eq. 2.1), so its poles are the roots of
        ``z^n − a_i1 z^(n−1) − … − a_in``; a radius ≥ 1 marks a local model whose free run
        diverges where it dominates. A diagnostic only: the blended network can be unstable
        with stable local models (and stable with an unstable one that never dominates).
        """
        a = self.theta[:, self.parameter_slices()["output"]]
        if a.shape[1] == 0:
            return np.zeros(self.n_local_models)
        return np.array([np.abs(np.roots(np.r_[1.0, -row])).max() for row in a])

    # -- signals ---------------------------------------------------------------------------
    def normalise(self, column: str, values: np.ndarray) -> np.ndarray:
        """Map a physical signal to the normalised 0..1 scale of the training data."""
        low, high = self.scalers[column]
        return (np.asarray(values, float) - low) / (high - low)

    def denormalise_output(self, values: np.ndarray) -> np.ndarray:
        """Map normalised outputs back to volts."""
        low, high = self.scalers[OUTPUT_COLUMN]
        return np.asarray(values, float) * (high - low) + low

    def partition_matrix(self, frame: pd.DataFrame) -> np.ndarray:
        """Normalised partition variables ``z(k)``, shape (N, φ)."""
        self._require(frame, self.partition_columns)
        return np.column_stack(
            [self.normalise(c, frame[c].to_numpy(float)) for c in self.partition_columns]
        )

    def exogenous_regressors(self, frame: pd.DataFrame) -> np.ndarray:
        """Input lags and bias of eq. 2.1 for ``k = max_lag .. N-1``, shape (N - L, p - n)."""
        self._require(frame, [t.column for t in self.inputs])
        n_samples, lag = len(frame), self.max_lag
        if n_samples <= lag:
            raise ValueError(f"expected more than {lag} samples (the largest lag), got {n_samples}")
        columns = []
        for term in self.inputs:
            u = self.normalise(term.column, frame[term.column].to_numpy(float))
            for j in range(term.delay, term.delay + term.order + 1):
                columns.append(u[lag - j : n_samples - j])
        columns.append(np.ones(n_samples - lag))
        return np.column_stack(columns)

    def output_regressors(self, y_norm: np.ndarray) -> np.ndarray:
        """Output lags ``y(k-1) … y(k-n)`` for ``k = max_lag .. N-1``, shape (N - L, n)."""
        n_samples, lag = y_norm.size, self.max_lag
        if self.output_order == 0:
            return np.empty((n_samples - lag, 0))
        return np.column_stack(
            [y_norm[lag - j : n_samples - j] for j in range(1, self.output_order + 1)]
        )

    def validities(self, frame: pd.DataFrame) -> np.ndarray:
        """``Φ_i(k)`` (eq. 2.4) for every sample, shape (N, M)."""
        return validity(self.partition_matrix(frame), self.lower, self.upper, self.k_sigma)

    # -- use -------------------------------------------------------------------------------
    def simulate(self, frame: pd.DataFrame, y_init: np.ndarray | None = None) -> np.ndarray:
        """Free-run output (volts) for the inputs in ``frame``; the output is fed back.

        The first ``max_lag`` outputs are the initial condition: ``y_init`` or, if omitted,
        the measured ``voltage_V`` of the frame.
        """
        check_sampling(frame, self.dt_s)
        lag = self.max_lag
        if y_init is None:
            self._require(frame, [OUTPUT_COLUMN])
            y_init = frame[OUTPUT_COLUMN].to_numpy(float)[:lag]
        y_init = np.asarray(y_init, float)
        if y_init.shape != (lag,):
            raise ValueError(f"y_init: expected {lag} initial outputs, got shape {y_init.shape}")
        self._require(frame, [t.column for t in self.inputs])
        if len(frame) <= lag:
            raise ValueError(
                f"expected more than {lag} samples (the largest lag), got {len(frame)}"
            )
        columns = list(dict.fromkeys(t.column for t in self.inputs))
        inputs = np.column_stack([self.normalise(c, frame[c].to_numpy(float)) for c in columns])
        term_column, term_lag = [], []
        for term in self.inputs:
            for j in range(term.delay, term.delay + term.order + 1):
                term_column.append(columns.index(term.column))
                term_lag.append(j)
        centers, inv_sigmas, dim_start, factor_index = self._membership_factors()
        y = np.zeros(len(frame))
        y[:lag] = self.normalise(OUTPUT_COLUMN, y_init)
        lmn_free_run(
            np.ascontiguousarray(self.partition_matrix(frame), float),
            centers,
            inv_sigmas,
            dim_start,
            factor_index,
            np.ascontiguousarray(self.theta),
            inputs,
            np.array([*term_column, -1], np.int64),
            np.array([*term_lag, 0], np.int64),
            y,
            lag,
        )
        return self.denormalise_output(y)

    def _membership_factors(self) -> tuple[np.ndarray, ...]:
        """The distinct per-dimension Gaussian factors of eq. 2.5: centres (U,), inverse widths
        (U,), each dimension's first factor (φ + 1,), and each model's factor per dimension
        (M, φ)."""
        centers, sigmas = centers_and_sigmas(self.lower, self.upper, self.k_sigma)
        index = np.empty(centers.shape, np.int64)
        pair_c, pair_s, starts = [], [], [0]
        for d in range(centers.shape[1]):
            pairs, inverse = np.unique(
                np.column_stack([centers[:, d], sigmas[:, d]]), axis=0, return_inverse=True
            )
            index[:, d] = starts[-1] + inverse.reshape(-1)
            pair_c += pairs[:, 0].tolist()
            pair_s += pairs[:, 1].tolist()
            starts.append(starts[-1] + len(pairs))
        return np.array(pair_c), 1.0 / np.array(pair_s), np.array(starts, np.int64), index

    def predict(
        self, frame: pd.DataFrame, outputs: np.ndarray | None = None, steps_ahead: int = 1
    ) -> np.ndarray:
        """Series-parallel prediction (volts): ``y(k)`` from outputs measured up to ``k - h``.

        ``outputs`` defaults to the frame's ``voltage_V``; the first ``max_lag`` samples are
        returned as measured.
        """
        check_sampling(frame, self.dt_s)
        if int(steps_ahead) != steps_ahead or steps_ahead < 1:
            raise ValueError(f"steps_ahead: expected an integer >= 1, got {steps_ahead!r}")
        if outputs is None:
            self._require(frame, [OUTPUT_COLUMN])
            outputs = frame[OUTPUT_COLUMN].to_numpy(float)
        y = self.normalise(OUTPUT_COLUMN, np.asarray(outputs, float))
        if y.shape != (len(frame),):
            raise ValueError(f"outputs: expected shape ({len(frame)},), got {y.shape}")
        a, e = self._recursion_terms(frame)
        lag = self.max_lag
        preds = [y]  # preds[s][k]: y(k) predicted s steps ahead; preds[0] = measured
        for s in range(1, int(steps_ahead) + 1):
            p = y.copy()
            acc = e.copy()
            for j in range(1, self.output_order + 1):
                source = preds[max(s - j, 0)]
                acc += a[:, j - 1] * source[lag - j : len(y) - j]
            p[lag:] = acc
            preds.append(p)
        return self.denormalise_output(preds[-1])

    def _recursion_terms(self, frame: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated output coefficients ``a(k)`` (N-L, n) and exogenous part ``e(k)``."""
        lag, n = self.max_lag, self.output_order
        mu, total = memberships(
            self.partition_matrix(frame)[lag:], self.lower, self.upper, self.k_sigma
        )
        x_u = self.exogenous_regressors(frame)
        blended = (mu @ self.theta) / total[:, None]  # Σ_i Φ_i ϑ_i, eq. 2.3-2.4
        a = np.ascontiguousarray(blended[:, :n])
        e = np.einsum("kp,kp->k", x_u, blended[:, n:])
        return a, e

    # -- checks ----------------------------------------------------------------------------
    def _require(self, frame: pd.DataFrame, columns: Sequence[str]) -> None:
        if not isinstance(frame, pd.DataFrame):
            raise TypeError(f"expected a pandas DataFrame, got {type(frame).__name__}")
        missing = [c for c in columns if c not in frame.columns]
        if missing:
            raise ValueError(
                f"the model needs column(s) {missing}; the table has {list(frame.columns)}"
            )

    def _check(self) -> None:
        m, p = self.theta.shape
        phi_dim = len(self.partition_columns)
        if self.output_order < 0:
            raise ValueError(f"output_order: expected >= 0, got {self.output_order}")
        if OUTPUT_COLUMN in self.partition_columns:
            raise ValueError("the partition space may hold exogenous signals only, not voltage_V")
        if p != self.n_parameters:
            raise ValueError(f"theta: expected {self.n_parameters} parameters per model, got {p}")
        if self.lower.shape != (m, phi_dim) or self.upper.shape != (m, phi_dim):
            raise ValueError(
                f"lower/upper: expected shape ({m}, {phi_dim}), got {self.lower.shape}, "
                f"{self.upper.shape}"
            )
        if self.k_sigma.shape != (phi_dim,) or np.any(self.k_sigma <= 0.0):
            raise ValueError(f"k_sigma: expected {phi_dim} positive factors, got {self.k_sigma}")
        needed = {OUTPUT_COLUMN, *self.partition_columns, *(t.column for t in self.inputs)}
        missing = sorted(needed - set(self.scalers))
        if missing:
            raise ValueError(f"scalers: no range for column(s) {missing}")
        if any(not high > low for low, high in self.scalers.values()):
            raise ValueError("scalers: expected high > low for every column")
        if not self.dt_s > 0.0:
            raise ValueError(f"dt_s: expected a positive interval, got {self.dt_s}")
        for name, array in (("theta", self.theta), ("lower", self.lower), ("upper", self.upper)):
            if not np.isfinite(array).all():
                raise ValueError(f"{name}: expected finite values")
        if np.any(self.upper <= self.lower):
            raise ValueError("partitions: expected upper > lower in every dimension")
