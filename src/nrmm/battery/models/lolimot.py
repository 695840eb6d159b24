"""LOLIMOT: local linear model tree construction of an LMN (section 2.2.2, extensions 2.2.3).

1. Start from the user's prepartition (a grid of initial cuts per partition dimension, e.g.
   hysteresis 2 × temperature 3 = 6 partitions) instead of one global partition.
2. Fit every local model by weighted least squares on the series-parallel (one-step)
   regression, regularised towards the global linear model (so a prepartition cell without
   data falls back to the global model instead of to zero); with a ``stability_bound`` the
   least squares are constrained to ``Σ_j |a_ij| ≤ ρ_max`` (:mod:`.stability`). Before any
   fit the input lags and bias of the stacked regressor are checked for linearly dependent
   columns (:mod:`.regressor_rank`).
3. Repeat until ``M`` local models: take the worst local model (largest validity-weighted
   loss), try an axis-orthogonal halving split in every *allowed* dimension (forbidden
   dimensions are never split), re-estimate the two halves, keep the split with the lowest
   global loss. The loss is the one-step error (default) or, with ``selection="free-run"``,
   the free-run simulation error. The free-run error is always reported (``history_``).

All signals are normalised to 0..1 inside; the work is blocked over samples so memory stays
at a few columns of ``N`` beyond the regressor matrix itself.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from nrmm.battery.models.lmn import OUTPUT_COLUMN, InputTerm, LocalModelNetwork, check_sampling
from nrmm.battery.models.monotone import nonnegative_least_squares
from nrmm.battery.models.regressor_rank import check_regressor_rank
from nrmm.battery.models.stability import constrained_least_squares
from nrmm.battery.models.validity import centers_and_sigmas, log_memberships

__all__ = ["Lolimot"]

_BLOCK = 200_000


class Lolimot:
    """LOLIMOT estimator of a :class:`~nrmm.battery.models.lmn.LocalModelNetwork`.

    Parameters
    ----------
    inputs
        Input space Q (:class:`~nrmm.battery.models.lmn.InputTerm` per input).
    partition_columns
        Partition space Z (column names).
    k_sigma
        Sharpness factor per partition dimension (eq. 2.6).
    dt_s
        Sampling interval of the model; every training table must step by it.
    output_order
        ``n``.
    n_local_models
        ``M``: stop when the network has this many local models.
    initial_cuts
        ``{column: (cut, ...)}``: prepartition cuts in physical units (e.g. current 0 A).
    initial_partitions
        ``{column: count}``: prepartition into equal parts of the training range.
    split_columns
        Dimensions LOLIMOT may split (default all); the others are forbidden.
    regularization
        Ridge weight, relative to the local model's total validity, towards the global model.
    selection
        ``"one-step"`` or ``"free-run"``: the loss that ranks models and splits.
    min_weight
        Least total validity of each half of a split (default ``10 p``).
    track_free_run
        Record the free-run error after every iteration (else only at the end).
    stability_bound
        ``ρ_max < 1``: every local model is estimated under ``Σ_j |a_ij| ≤ ρ_max``
        (:mod:`nrmm.battery.models.stability`); ``None``: unconstrained.
    nonnegative_columns
        Inputs of order 0 whose coefficient every local model keeps ``≥ 0``
        (:mod:`nrmm.battery.models.monotone`; a network without output feedback only).
    """

    def __init__(
        self,
        inputs: Sequence[InputTerm],
        partition_columns: Sequence[str],
        k_sigma: Sequence[float],
        dt_s: float,
        output_order: int = 5,
        n_local_models: int = 30,
        initial_cuts: Mapping[str, Sequence[float]] | None = None,
        initial_partitions: Mapping[str, int] | None = None,
        split_columns: Sequence[str] | None = None,
        regularization: float = 1e-6,
        selection: str = "one-step",
        min_weight: float | None = None,
        track_free_run: bool = True,
        stability_bound: float | None = None,
        nonnegative_columns: Sequence[str] = (),
    ) -> None:
        self.inputs = inputs
        self.partition_columns = partition_columns
        self.k_sigma = k_sigma
        self.dt_s = dt_s
        self.output_order = output_order
        self.n_local_models = n_local_models
        self.initial_cuts = initial_cuts
        self.initial_partitions = initial_partitions
        self.split_columns = split_columns
        self.regularization = regularization
        self.selection = selection
        self.min_weight = min_weight
        self.track_free_run = track_free_run
        self.stability_bound = stability_bound
        self.nonnegative_columns = nonnegative_columns

    # -- public ----------------------------------------------------------------------------
    def fit(
        self,
        frames: pd.DataFrame | Sequence[pd.DataFrame],
        record_weights: Sequence[float] | None = None,
    ) -> Lolimot:
        """Construct the network from one or more contiguous, uniformly sampled tables.

        ``record_weights`` (one per table, default all 1) weight each table's squared errors
        in every least-squares fit and in the losses that choose the splits: a weight of 2
        counts a table as if it were there twice. The ``min_weight`` support of a split counts
        samples, unweighted.

        Sets ``network_`` (the :class:`LocalModelNetwork`), ``history_`` (one dict per
        iteration: ``n_local_models, split_model, split_column, one_step_rmse_V,
        free_run_rmse_V``), ``n_samples_`` and ``splits_`` (the split positions, physical).
        """
        frames = [frames] if isinstance(frames, pd.DataFrame) else list(frames)
        self._validate(frames)
        template = self._template(frames)
        x, y, z = self._stack(template, frames)
        fw = _record_weights(frames, record_weights)
        w = np.repeat(fw, [len(f) - template.max_lag for f in frames])
        # the input lags and the bias: a dependence there is structural (an input that is a
        # linear filter of another's history); output lags can only be dependent on noise-free
        # data of a lower-order system, which the ridge term handles
        n_out = template.output_order
        check_regressor_rank(
            (x[sl, n_out:] for sl in _blocks(y.size)), template.regressor_names()[n_out:]
        )
        self.n_samples_ = int(y.size)
        lower, upper = self._prepartition(template)
        p = template.n_parameters
        min_weight = 10.0 * p if self.min_weight is None else float(self.min_weight)
        allowed = self._allowed_dims()
        k_sigma = np.asarray(self.k_sigma, float)

        self._nonnegative = _indices(template, self.nonnegative_columns)
        prior = _solve_wls(*_normal_equations(x, y, w), None, 0.0, self._bound(), self._nonnegative)
        # cached per local model: log-memberships (eq. 2.5) and local outputs (eq. 2.2)
        log_mu = log_memberships(z, *centers_and_sigmas(lower, upper, k_sigma))
        phi = _softmax(log_mu)
        theta = np.vstack([self._wls(x, y, phi[:, i] * w, prior) for i in range(len(lower))])
        y_loc = x @ theta.T
        self.history_: list[dict[str, Any]] = []
        self.splits_: list[dict[str, Any]] = []
        state = _State(lower, upper, theta, log_mu, y_loc, phi)
        net = self._network(template, lower, upper, theta)
        local_loss = self._record(net, frames, (y, w, fw), state, None)
        while len(state.lower) < self.n_local_models:
            best = None
            for worst in np.argsort(local_loss)[::-1]:
                best = self._best_split(
                    template,
                    frames,
                    x,
                    (y, w, fw),
                    z,
                    state,
                    int(worst),
                    allowed,
                    prior,
                    min_weight,
                )
                if best is not None:
                    break
            if best is None:
                break
            state, info = best
            net = self._network(template, state.lower, state.upper, state.theta)
            self.splits_.append(info)
            local_loss = self._record(net, frames, (y, w, fw), state, info)
        self.network_ = net
        if not self.track_free_run:
            self.history_[-1]["free_run_rmse_V"] = self._free_run_rmse(net, frames)
        return self

    # -- construction ----------------------------------------------------------------------
    def _template(self, frames: list[pd.DataFrame]) -> LocalModelNetwork:
        columns = {OUTPUT_COLUMN, *self.partition_columns, *(t.column for t in self.inputs)}
        scalers = {}
        for column in sorted(columns):
            values = np.concatenate([f[column].to_numpy(float) for f in frames])
            low, high = float(values.min()), float(values.max())
            scalers[column] = (low, high if high > low else low + 1.0)
        phi = len(self.partition_columns)
        p = self.output_order + sum(t.order + 1 for t in self.inputs) + 1
        return LocalModelNetwork(
            self.inputs,
            self.partition_columns,
            self.k_sigma,
            self.output_order,
            scalers,
            np.zeros((1, phi)),
            np.ones((1, phi)),
            np.zeros((1, p)),
            self.dt_s,
        )

    def _network(
        self, template: LocalModelNetwork, lower: np.ndarray, upper: np.ndarray, theta: np.ndarray
    ) -> LocalModelNetwork:
        return LocalModelNetwork(
            template.inputs,
            template.partition_columns,
            template.k_sigma,
            template.output_order,
            template.scalers,
            lower,
            upper,
            theta,
            template.dt_s,
        )

    def _stack(self, net: LocalModelNetwork, frames: list[pd.DataFrame]) -> tuple[np.ndarray, ...]:
        xs, ys, zs = [], [], []
        lag = net.max_lag
        for frame in frames:
            y = net.normalise(OUTPUT_COLUMN, frame[OUTPUT_COLUMN].to_numpy(float))
            xs.append(np.hstack([net.output_regressors(y), net.exogenous_regressors(frame)]))
            ys.append(y[lag:])
            zs.append(net.partition_matrix(frame)[lag:])
        return np.vstack(xs), np.concatenate(ys), np.vstack(zs)

    def _prepartition(self, net: LocalModelNetwork) -> tuple[np.ndarray, np.ndarray]:
        edges_per_dim = []
        cuts = dict(self.initial_cuts or {})
        counts = dict(self.initial_partitions or {})
        for column in self.partition_columns:
            if column in cuts:
                low, high = net.scalers[column]
                edges = sorted(net.normalise(column, np.asarray(cuts[column], float)).tolist())
                if any(not 0.0 < c < 1.0 for c in edges):
                    raise ValueError(
                        f"initial_cuts[{column!r}]: expected cuts inside the training range "
                        f"[{low:g}, {high:g}], got {list(cuts[column])}"
                    )
                edges_per_dim.append([0.0, *edges, 1.0])
            else:
                count = int(counts.get(column, 1))
                edges_per_dim.append(np.linspace(0.0, 1.0, count + 1).tolist())
        lower, upper = [], []
        for cell in itertools.product(*[range(len(e) - 1) for e in edges_per_dim]):
            lower.append([edges_per_dim[j][c] for j, c in enumerate(cell)])
            upper.append([edges_per_dim[j][c + 1] for j, c in enumerate(cell)])
        return np.array(lower), np.array(upper)

    def _allowed_dims(self) -> list[int]:
        if self.split_columns is None:
            return list(range(len(self.partition_columns)))
        unknown = [c for c in self.split_columns if c not in self.partition_columns]
        if unknown:
            raise ValueError(
                f"split_columns: {unknown} not in the partition space "
                f"{list(self.partition_columns)}"
            )
        return [self.partition_columns.index(c) for c in self.split_columns]

    # -- estimation ------------------------------------------------------------------------
    def _wls(self, x: np.ndarray, y: np.ndarray, w: np.ndarray, prior: np.ndarray) -> np.ndarray:
        """Regularised weighted least squares of one local model (validities ``w``)."""
        gram, rhs = _normal_equations(x, y, w)
        lam = self.regularization * max(float(w.sum()), 1.0)
        return _solve_wls(gram, rhs, prior, lam, self._bound(), self._nonnegative)

    def _bound(self) -> tuple[int, float] | None:
        if self.stability_bound is None:
            return None
        return self.output_order, float(self.stability_bound)

    def _best_split(self, template, frames, x, yw, z, state, worst, allowed, prior, min_weight):
        (y, w, fw), best, best_loss = yw, None, np.inf
        k_sigma = np.asarray(self.k_sigma, float)
        for dim in allowed:
            mid = 0.5 * (state.lower[worst, dim] + state.upper[worst, dim])
            halves_lower = np.repeat(state.lower[worst : worst + 1], 2, axis=0)
            halves_upper = np.repeat(state.upper[worst : worst + 1], 2, axis=0)
            halves_upper[0, dim], halves_lower[1, dim] = mid, mid
            lower = np.vstack([np.delete(state.lower, worst, 0), halves_lower])
            upper = np.vstack([np.delete(state.upper, worst, 0), halves_upper])
            log_mu = np.hstack(
                [
                    np.delete(state.log_mu, worst, 1),
                    log_memberships(z, *centers_and_sigmas(halves_lower, halves_upper, k_sigma)),
                ]
            )
            phi = _softmax(log_mu)
            if phi[:, -2:].sum(axis=0).min() < min_weight:
                continue
            new = np.vstack([self._wls(x, y, phi[:, -1 - h] * w, prior) for h in (1, 0)])
            theta = np.vstack([np.delete(state.theta, worst, 0), new])
            y_loc = np.hstack([np.delete(state.y_loc, worst, 1), x @ new.T])
            candidate = _State(lower, upper, theta, log_mu, y_loc, phi)
            if self.selection == "free-run":
                net = self._network(template, lower, upper, theta)
                loss = self._free_run_rmse(net, frames, fw)
            else:
                loss = float(np.mean(w * (y - candidate.output()) ** 2))
            if loss < best_loss:
                low, high = template.scalers[self.partition_columns[dim]]
                info = {
                    "model": worst,
                    "column": self.partition_columns[dim],
                    "at": float(low + mid * (high - low)),
                    "loss": loss,
                }
                best, best_loss = (candidate, info), loss
        return best

    def _record(self, net, frames, yw, state, info) -> np.ndarray:
        """Append the iteration to ``history_`` (unweighted errors); return the weighted local
        losses for the next split."""
        y, w, fw = yw
        err2 = (y - state.output()) ** 2
        low, high = net.scalers[OUTPUT_COLUMN]
        entry = {
            "n_local_models": net.n_local_models,
            "split_model": None if info is None else info["model"],
            "split_column": None if info is None else info["column"],
            "one_step_rmse_V": float(np.sqrt(err2.mean())) * (high - low),
            "free_run_rmse_V": None,
        }
        if self.track_free_run or self.selection == "free-run":
            entry["free_run_rmse_V"] = self._free_run_rmse(net, frames)
        self.history_.append(entry)
        if self.selection == "free-run":
            losses = np.zeros(net.n_local_models)
            for frame, weight in zip(frames, fw, strict=True):
                err = (net.simulate(frame) - frame[OUTPUT_COLUMN].to_numpy(float))[net.max_lag :]
                losses += weight * (err**2) @ net.validities(frame)[net.max_lag :]
            return losses
        return (w * err2) @ state.phi  # validity-weighted one-step loss per local model

    @staticmethod
    def _free_run_rmse(
        net: LocalModelNetwork, frames: list[pd.DataFrame], weights: Sequence[float] | None = None
    ) -> float:
        sse, count = 0.0, 0.0
        for n, frame in enumerate(frames):
            weight = 1.0 if weights is None else float(weights[n])
            err = (net.simulate(frame) - frame[OUTPUT_COLUMN].to_numpy(float))[net.max_lag :]
            sse += weight * float(np.sum(err**2)) if np.isfinite(err).all() else np.inf
            count += weight * err.size
        return float(np.sqrt(sse / count))

    def _validate(self, frames: list[pd.DataFrame]) -> None:
        if self.selection not in ("one-step", "free-run"):
            raise ValueError(
                f"selection: expected 'one-step' or 'free-run', got {self.selection!r}"
            )
        if int(self.n_local_models) != self.n_local_models or self.n_local_models < 1:
            raise ValueError(
                f"n_local_models: expected an integer >= 1, got {self.n_local_models!r}"
            )
        if self.stability_bound is not None and not 0.0 < self.stability_bound < 1.0:
            raise ValueError(
                f"stability_bound: expected 0 < ρ_max < 1 (or None), got {self.stability_bound}"
            )
        if not self.regularization >= 0.0:
            raise ValueError(f"regularization: expected >= 0, got {self.regularization}")
        if len(self.k_sigma) != len(self.partition_columns):
            raise ValueError(
                f"k_sigma: expected one factor per partition column "
                f"({len(self.partition_columns)}),"
                f" got {len(self.k_sigma)}"
            )
        if not frames:
            raise ValueError("fit: expected at least one training table, got none")
        for n, frame in enumerate(frames):
            if not isinstance(frame, pd.DataFrame):
                raise TypeError(f"fit: table {n}: expected a DataFrame, got {type(frame).__name__}")
            check_sampling(frame, self.dt_s)


class _State:
    """Partitions, parameters and the per-model caches of one LOLIMOT iteration."""

    def __init__(self, lower, upper, theta, log_mu, y_loc, phi) -> None:
        self.lower, self.upper, self.theta = lower, upper, theta
        self.log_mu, self.y_loc, self.phi = log_mu, y_loc, phi

    def output(self) -> np.ndarray:
        """Global one-step output (eq. 2.3), normalised."""
        return np.einsum("km,km->k", self.phi, self.y_loc)


def _softmax(log_mu: np.ndarray) -> np.ndarray:
    """Normalised validities (eq. 2.4) from log-memberships, blocked over samples."""
    out = np.empty_like(log_mu)
    for sl in _blocks(log_mu.shape[0]):
        block = log_mu[sl] - log_mu[sl].max(axis=1, keepdims=True)
        np.exp(block, out=block)
        out[sl] = block / block.sum(axis=1, keepdims=True)
    return out


def _record_weights(
    frames: list[pd.DataFrame], record_weights: Sequence[float] | None
) -> np.ndarray:
    """One weight per table (default 1), checked."""
    if record_weights is None:
        return np.ones(len(frames))
    weights = np.asarray(record_weights, float)
    if weights.shape != (len(frames),):
        raise ValueError(
            f"record_weights: expected one weight per table ({len(frames)}), got {weights.shape}"
        )
    if not (np.isfinite(weights).all() and (weights >= 0.0).all() and weights.max() > 0.0):
        raise ValueError(
            f"record_weights: expected finite weights >= 0, not all zero, got {weights.tolist()}"
        )
    return weights


def _normal_equations(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    gram, rhs = np.zeros((x.shape[1], x.shape[1])), np.zeros(x.shape[1])
    for sl in _blocks(y.size):
        gram += x[sl].T @ (w[sl, None] * x[sl])
        rhs += x[sl].T @ (w[sl] * y[sl])
    return gram, rhs


def _solve_wls(
    gram: np.ndarray,
    rhs: np.ndarray,
    prior: np.ndarray | None,
    lam: float,
    bound: tuple[int, float] | None = None,
    nonnegative: Sequence[int] = (),
) -> np.ndarray:
    """``argmin Σ w e² + lam ‖ϑ - prior‖²`` from the normal equations, optionally under the
    stability bound ``(n, ρ_max)``: ``Σ_{j<n} |ϑ_j| ≤ ρ_max``, or with the coefficients
    ``nonnegative`` kept ``≥ 0``."""
    p = gram.shape[0]
    prior = np.zeros(p) if prior is None else prior
    lam = max(lam, 1e-12 * float(np.trace(gram)) / p, 1e-12)
    hessian, target = gram + lam * np.eye(p), rhs + lam * prior
    if bound is None or bound[0] == 0:  # no output coefficients: nothing to bound
        return nonnegative_least_squares(hessian, target, nonnegative)
    return constrained_least_squares(hessian, target, bound[0], bound[1])


def _indices(template: LocalModelNetwork, columns: Sequence[str]) -> list[int]:
    """The regressor positions of the order-0 inputs ``columns``."""
    slices = template.parameter_slices()
    out = []
    for column in columns:
        sl = slices.get(column)
        if sl is None or sl.stop - sl.start != 1:
            raise ValueError(f"nonnegative_columns: {column!r} is not an input of order 0 in Q")
        out.append(sl.start)
    if out and template.output_order > 0:
        raise ValueError("nonnegative_columns: only for a network without output feedback")
    return out


def _blocks(n: int) -> list[slice]:
    return [slice(s, min(s + _BLOCK, n)) for s in range(0, n, _BLOCK)]
