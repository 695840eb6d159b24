"""Short-term load prediction by discrete Bayesian inference (section 4.4.1, eq. 4.75-4.78).

Inputs (eq. 4.78) ``u = [α, |n_GW|, P_load, Δ²(filt(P_load))]`` (accelerator, absolute driving
speed, load, second backward difference of the low-pass filtered load, τ = 0.2 s) are put into
6, 4, 24 and 6 classes, the load ``P_load(k+h)`` into 24 output classes ψ_h,j; all edges are
equidistant over the training range (values outside it fall into the edge classes).

For every horizon step h = 1..n_p, prior and likelihood are counted on the training data shifted
by h samples, and Bayes' theorem (eq. 4.75) gives the posterior of each output class given the
joint input configuration Φ:

.. math::
    P(\\psi_{hj} \\mid \\Phi) = \\frac{P(\\Phi \\mid \\psi_{hj}) P(\\psi_{hj})}{P(\\Phi)}
    = \\frac{N_h(\\Phi, j)}{N_h(\\Phi)}

Where the configuration was seen, but fewer than ``min_joint_count`` times, the likelihood is
factored (naive Bayes): ``P(Φ|ψ) ≈ Π_i P(φ_i|ψ)`` with Laplace smoothing ``λ``, over the inputs
whose class occurs in training; a configuration never seen in training has the prior as its
posterior (nothing was learned about it).

**Confidence and fall-back.** A prediction is only as good as the evidence behind it. For every
(h, configuration) the *confidence* is the posterior mass within one class of the most probable
class (the probability that the load lies within about one class width of the prediction). Where
the configuration was never seen, or its confidence is below ``min_confidence``, the trajectory
holds the measured load instead (persistence, ``z_h = P_load(k)``): the controller that consumes
``Z_LP`` then acts exactly as without prediction at that step (``ΔZ_LP = 0``), so an unknown or
undecided situation can never be predicted worse than by persistence. The prior (a flat mean of
the whole training session) is never used as a prediction. The default ``min_confidence`` was
chosen on a split of the training session (``experiments/exp_engine.py``, part "lp-threshold").

The trajectory ``Z_LP`` (eq. 4.76) takes per step the most probable class and its upper edge
("the corresponding maximum load value", ``representative="max"``) or the mean training load of
that class (``"mean"``), or, as an extension, the posterior mean load (``"expected"``); eq. 4.77
gives its increments. The most probable class of every
(h, configuration) is tabulated at fit time, so one online prediction is 25 table look-ups.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
from scipy.signal import lfilter

__all__ = ["BayesianLoadPredictor", "LoadPredictionState", "incremental_trajectory"]

_INPUTS = ("accelerator", "abs_driving_speed_m_s", "load_power_W", "d2_filtered_load_W")


class LoadPredictionState(NamedTuple):
    """Online memory: the last two filtered load values."""

    filtered_W: float
    filtered_prev_W: float


def incremental_trajectory(z_lp: np.ndarray, load_power_W: float) -> np.ndarray:
    """ΔZ_LP of eq. 4.77: ``z_1 − P_load(k)``, then ``z_i − z_(i−1)``."""
    z = np.asarray(z_lp, float)
    out = np.empty_like(z)
    out[0] = z[0] - load_power_W  # eq. 4.77, i = 1
    out[1:] = z[1:] - z[:-1]  # eq. 4.77, else
    return out


def _mass_near(posterior: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Posterior mass of the classes ``centre − 1 .. centre + 1`` of each row."""
    n = posterior.shape[1]
    cols = np.arange(n)[None, :]
    near = np.abs(cols - np.asarray(centre)[:, None]) <= 1
    return np.where(near, posterior, 0.0).sum(axis=1)


def _classes(x: np.ndarray, lo: float, hi: float, n: int) -> np.ndarray:
    """Equidistant classes over [lo, hi], outside values in the edge classes."""
    if hi <= lo:
        return np.zeros(np.shape(x), dtype=np.int64)
    c = np.floor((np.asarray(x, float) - lo) / (hi - lo) * n).astype(np.int64)
    return np.clip(c, 0, n - 1)


class BayesianLoadPredictor:
    """Discrete Bayesian short-term load predictor (scikit-learn style).

    Parameters
    ----------
    n_input_classes : tuple of 4 int
        Classes of α, |driving speed|, P_load, Δ²(filt P_load) (default 6, 4, 24, 6).
    n_output_classes : int
        Load classes of the prediction (default 24).
    horizon : int
        n_p (default 25).
    filter_tau_s : float
        Time constant of filt() (default 0.2 s).
    dt_s : float
        Sampling time of the data (0.01 s).
    representative : {"max", "mean", "expected"}
        Load of the most probable class: its upper edge (the dissertation), or the mean training
        load in it; ``"expected"``: the posterior mean over all classes (an extension).
    min_joint_count : int
        Fewer joint observations than this: factored likelihood.
    laplace : float
        λ of the factored likelihoods.
    min_confidence : float
        In 0..1: below this confidence (posterior mass within one class of the most probable one)
        a horizon step falls back to persistence; unseen configurations always do.
    """

    def __init__(
        self,
        n_input_classes: tuple[int, int, int, int] = (6, 4, 24, 6),
        n_output_classes: int = 24,
        horizon: int = 25,
        filter_tau_s: float = 0.2,
        dt_s: float = 0.01,
        representative: str = "max",
        min_joint_count: int = 3,
        laplace: float = 1.0,
        min_confidence: float = 0.5,
    ) -> None:
        self.n_input_classes = n_input_classes
        self.n_output_classes = n_output_classes
        self.horizon = horizon
        self.filter_tau_s = filter_tau_s
        self.dt_s = dt_s
        self.representative = representative
        self.min_joint_count = min_joint_count
        self.laplace = laplace
        self.min_confidence = min_confidence

    # -- features ------------------------------------------------------------------------------
    def _check_params(self) -> None:
        if len(self.n_input_classes) != 4 or min(self.n_input_classes) < 1:
            raise ValueError(
                f"n_input_classes: expected 4 integers >= 1, got {self.n_input_classes!r}"
            )
        if self.n_output_classes < 1 or self.horizon < 1:
            raise ValueError(
                f"n_output_classes, horizon: expected >= 1, got {self.n_output_classes!r}, "
                f"{self.horizon!r}"
            )
        if self.representative not in ("max", "mean", "expected"):
            raise ValueError(
                f"representative: expected 'max', 'mean' or 'expected', got {self.representative!r}"
            )
        if not (math.isfinite(self.min_confidence) and 0.0 <= self.min_confidence <= 1.0):
            raise ValueError(
                f"min_confidence: expected a probability in 0..1, got {self.min_confidence!r}"
            )
        if not (self.filter_tau_s > 0 and self.dt_s > 0 and self.laplace >= 0):
            raise ValueError(
                f"filter_tau_s, dt_s > 0 and laplace >= 0 expected, got {self.filter_tau_s!r}, "
                f"{self.dt_s!r}, {self.laplace!r}"
            )

    def features(self, table: pd.DataFrame) -> np.ndarray:
        """The inputs of eq. 4.78 for every row, ``(n, 4)``, causal (filter from the first row)."""
        for column in ("load_power_W", "accelerator", "driving_speed_m_s"):
            if column not in table.columns:
                raise ValueError(
                    f"table: expected column {column!r} for the load prediction, "
                    f"got {list(table.columns)}"
                )
        load = table["load_power_W"].to_numpy(float)
        a = math.exp(-self.dt_s / self.filter_tau_s)
        filt, _ = lfilter([1.0 - a], [1.0, -a], load, zi=[a * load[0]])
        d2 = np.zeros_like(filt)
        d2[2:] = filt[2:] - 2.0 * filt[1:-1] + filt[:-2]  # Δ²: dual backward difference
        return np.column_stack(
            [
                table["accelerator"].to_numpy(float),
                np.abs(table["driving_speed_m_s"].to_numpy(float)),
                load,
                d2,
            ]
        )

    def _config(self, features: np.ndarray) -> np.ndarray:
        """Joint configuration index of each row."""
        index = np.zeros(features.shape[0], dtype=np.int64)
        for i, n in enumerate(self.n_input_classes):
            lo, hi = self.input_ranges_[i]
            index = index * n + _classes(features[:, i], lo, hi, n)
        return index

    # -- fit -------------------------------------------------------------------------------------
    def fit(self, table: pd.DataFrame) -> BayesianLoadPredictor:
        """Count priors and likelihoods for h = 1..horizon on a duty-cycle table."""
        self._check_params()
        x = self.features(table)
        if x.shape[0] <= self.horizon + 2:
            raise ValueError(
                f"table: expected more than {self.horizon + 2} rows to train, got {x.shape[0]}"
            )
        if not np.all(np.isfinite(x)):
            raise ValueError("table: expected finite accelerator, driving speed and load values")
        self.input_ranges_ = [(float(x[:, i].min()), float(x[:, i].max())) for i in range(4)]
        load = x[:, 2]
        self.output_range_ = (float(load.min()), float(load.max()))
        n_out, n_h = self.n_output_classes, self.horizon
        n_conf = int(np.prod(self.n_input_classes))
        config = self._config(x)
        input_classes = [
            _classes(x[:, i], *self.input_ranges_[i], n) for i, n in enumerate(self.n_input_classes)
        ]
        out_class = _classes(load, *self.output_range_, n_out)
        self.joint_counts_ = np.zeros((n_h, n_conf, n_out), dtype=np.int64)
        self.marginal_counts_ = [
            np.zeros((n_h, n, n_out), dtype=np.int64) for n in self.n_input_classes
        ]
        sums = np.zeros((n_h, n_out))
        for h in range(1, n_h + 1):  # training data shifted by h (section 4.4.1)
            c, j = config[:-h], out_class[h:]
            self.joint_counts_[h - 1] = np.bincount(
                c * n_out + j, minlength=n_conf * n_out
            ).reshape(n_conf, n_out)
            for i, n in enumerate(self.n_input_classes):
                self.marginal_counts_[i][h - 1] = np.bincount(
                    input_classes[i][:-h] * n_out + j, minlength=n * n_out
                ).reshape(n, n_out)
            sums[h - 1] = np.bincount(j, weights=load[h:], minlength=n_out)
        self.prior_counts_ = self.joint_counts_.sum(axis=1)  # (n_h, n_out)
        lo, hi = self.output_range_
        upper = lo + (hi - lo) * np.arange(1, n_out + 1) / n_out
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(self.prior_counts_ > 0, sums / self.prior_counts_, upper[None, :])
        self.class_values_ = np.broadcast_to(upper, (n_h, n_out)).copy()
        if self.representative != "max":
            self.class_values_ = mean
        self.map_class_ = np.empty((n_h, n_conf), dtype=np.int64)
        self.trajectory_table_ = np.empty((n_h, n_conf))
        self.confidence_ = np.zeros((n_h, n_conf))
        for h in range(n_h):
            post = self._posterior_table(h)
            self.map_class_[h] = np.argmax(post, axis=1)
            if self.representative == "expected":
                self.trajectory_table_[h] = post @ mean[h]  # posterior mean load
            else:
                self.trajectory_table_[h] = self.class_values_[h, self.map_class_[h]]
            self.confidence_[h] = _mass_near(post, self.map_class_[h])
        seen = self.joint_counts_.sum(axis=2) > 0
        self.trusted_ = seen & (self.confidence_ >= self.min_confidence)
        return self

    def _posterior_table(self, h: int) -> np.ndarray:
        """Posterior of every configuration at horizon index h, ``(n_conf, n_out)``."""
        joint = self.joint_counts_[h].astype(float)
        seen = joint.sum(axis=1)
        posterior = joint / np.maximum(seen, 1.0)[:, None]  # eq. 4.75 with counted frequencies
        rare = (seen > 0) & (seen < self.min_joint_count)
        if np.any(rare):
            configs = np.flatnonzero(rare)
            posterior[configs] = self._factored(h, configs)
        prior = self.prior_counts_[h] / max(self.prior_counts_[h].sum(), 1)
        posterior[seen == 0] = prior  # unseen configuration: the prior
        return posterior

    def _factored(self, h: int, configs: np.ndarray) -> np.ndarray:
        """Naive-Bayes posterior for the given configurations (prior where nothing is known)."""
        prior = self.prior_counts_[h].astype(float)
        log_post = np.tile(np.log(np.maximum(prior, 1e-300)), (configs.size, 1))
        log_post[:, prior == 0] = -np.inf
        lam = self.laplace
        rest = configs.copy()
        parts = []
        for n in reversed(self.n_input_classes):
            parts.append(rest % n)
            rest //= n
        parts = parts[::-1]
        for i, n in enumerate(self.n_input_classes):
            counts = self.marginal_counts_[i][h].astype(float)  # (n_i, n_out)
            cls = parts[i]
            known = counts.sum(axis=1)[cls] > 0
            like = (counts[cls] + lam) / (prior[None, :] + lam * n)
            with np.errstate(divide="ignore"):
                log_like = np.log(like)
            log_post[known] += log_like[known]
        finite = np.isfinite(log_post).any(axis=1)
        post = np.zeros_like(log_post)
        if np.any(finite):
            shifted = log_post[finite] - log_post[finite].max(axis=1, keepdims=True)
            e = np.exp(shifted)
            post[finite] = e / e.sum(axis=1, keepdims=True)
        post[~finite] = prior / max(prior.sum(), 1.0)  # nothing known: the prior
        return post

    # -- predict ---------------------------------------------------------------------------------
    def posterior(self, features: np.ndarray, h: int) -> np.ndarray:
        """P(ψ_h,j | Φ) for one feature row ``(4,)`` at horizon step ``h`` (1-based)."""
        if not 1 <= h <= self.horizon:
            raise ValueError(f"h: expected 1..{self.horizon}, got {h!r}")
        config = int(self._config(np.asarray(features, float)[None, :])[0])
        joint = self.joint_counts_[h - 1, config].astype(float)
        if joint.sum() >= self.min_joint_count:
            return joint / joint.sum()  # eq. 4.75
        if joint.sum() == 0:
            prior = self.prior_counts_[h - 1].astype(float)
            return prior / prior.sum()
        return self._factored(h - 1, np.array([config]))[0]

    def predict(self, table: pd.DataFrame) -> np.ndarray:
        """Z_LP (eq. 4.76) for every row of a table, ``(n, horizon)`` in W.

        Steps without confidence hold the row's measured load (module docstring).
        """
        x = self.features(table)
        config = self._config(x)
        h = np.arange(self.horizon)
        z = self.trajectory_table_[h[None, :], config[:, None]]
        trusted = self.trusted_[h[None, :], config[:, None]]
        return np.where(trusted, z, x[:, 2:3])

    def trusted(self, table: pd.DataFrame) -> np.ndarray:
        """Which steps of :meth:`predict` come from the posterior, ``(n, horizon)`` bool."""
        config = self._config(self.features(table))
        h = np.arange(self.horizon)
        return self.trusted_[h[None, :], config[:, None]]

    def initial_state(self, load_power_W: float) -> LoadPredictionState:
        """Online filter memory for a start at ``load_power_W``."""
        return LoadPredictionState(float(load_power_W), float(load_power_W))

    def predict_step(
        self,
        state: LoadPredictionState,
        accelerator: float,
        abs_driving_speed_m_s: float,
        load_power_W: float,
    ) -> tuple[LoadPredictionState, np.ndarray]:
        """One online prediction: the new filter state and Z_LP ``(horizon,)`` in W."""
        a = math.exp(-self.dt_s / self.filter_tau_s)
        f = a * state.filtered_W + (1.0 - a) * load_power_W
        d2 = f - 2.0 * state.filtered_W + state.filtered_prev_W
        config = 0
        for value, (lo, hi), n in zip(
            (accelerator, abs_driving_speed_m_s, load_power_W, d2),
            self.input_ranges_,
            self.n_input_classes,
            strict=True,
        ):
            c = 0 if not (hi > lo and math.isfinite(value)) else int((value - lo) / (hi - lo) * n)
            config = config * n + (0 if c < 0 else (n - 1 if c >= n else c))
        z = np.where(self.trusted_[:, config], self.trajectory_table_[:, config], load_power_W)
        return LoadPredictionState(f, state.filtered_W), z

    def get_params(self) -> dict[str, Any]:
        """Hyperparameters (scikit-learn convention)."""
        return {
            k: getattr(self, k)
            for k in (
                "n_input_classes",
                "n_output_classes",
                "horizon",
                "filter_tau_s",
                "dt_s",
                "representative",
                "min_joint_count",
                "laplace",
                "min_confidence",
            )
        }
