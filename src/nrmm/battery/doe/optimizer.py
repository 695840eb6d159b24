r"""Projected gradient ascent on the D-criterion under current bounds (eq. 2.16, 2.23).

.. math::
    U^{(\nu+1)} = \Pi\big(U^{(\nu)} + \eta\, g^{(\nu)}\big), \quad
    g = \frac{dJ_D}{dU} \text{ (adjoint, } :func:`nrmm.battery.doe.fisher.log_det_and_gradient`)

``Π`` is the projection onto the sample-wise bounds ``U_min <= U <= U_max`` (a clip), or with
``charge_neutral`` onto the bounds intersected with ``Σ U(k) = 0``. The step ``η`` adapts: grown
by 1.5 after an improving step, halved and retried after a failing one, until no step improves
``J_D`` by more than ``tol`` or ``max_iter`` steps are done.
"""

from __future__ import annotations

import numpy as np

from nrmm.battery.doe.fisher import log_det_and_gradient, sensitivities
from nrmm.battery.models.cell import LmnCellModel

__all__ = ["DOptimalDesign", "project_charge_neutral"]


class DOptimalDesign:
    """Projected gradient ascent on ``log det I`` under sample-wise current bounds (eq. 2.23).

    Parameters
    ----------
    max_iter
        Largest number of gradient steps.
    tol
        Smallest improvement of ``J_D`` that counts (absolute, in nats).
    initial_step
        First step as a fraction of the mean bound width per unit of the largest gradient.
    noise_std_V
        Measurement noise ``σ`` of eq. 2.10 (shifts ``J_D`` only).
    temperature_degC, hysteresis_start
        Conditions of the design (constant temperature, hysteresis state before the record).
    seed
        Seed of the random start (uniform within the bounds) when no start is given.
    min_validity
        Local models whose mean validity over the start signal is below this are left out of
        the FIM (``active_models_``): the design cannot inform them.
    charge_neutral
        Also keep the net charge of the sequence at zero (the SoC ends where it started): the
        projection of eq. 2.23 is then onto the bounds intersected with ``Σ I(k) = 0``
        (:func:`project_charge_neutral`), an option beyond the dissertation that keeps each
        sequence at its SoC level.
    prior_information
        ``1/σ_ϑ²`` of a weak prior on every normalised parameter (Bayesian D-optimality,
        :func:`~nrmm.battery.doe.fisher.log_det_and_gradient`): without it, a sequence too short
        to move the SoC leaves each local model's SoC term and bias inseparable and the FIM
        singular. The default, ``σ_ϑ = 100`` (parameters are O(1) in normalised units), changes
        ``J_D`` only in directions the data do not inform; 0: the plain FIM of eq. 2.12.

    Attributes
    ----------
    current_A_, log_det_, n_iter_, history_ (``J_D`` after every accepted step),
    initial_log_det_, active_models_
    """

    def __init__(
        self,
        max_iter: int = 200,
        tol: float = 1e-4,
        initial_step: float = 0.1,
        noise_std_V: float = 1e-3,
        temperature_degC: float = 22.5,
        hysteresis_start: float = -1.0,
        seed: int = 0,
        min_validity: float = 1e-3,
        charge_neutral: bool = False,
        prior_information: float = 1e-4,
    ) -> None:
        self.prior_information = prior_information
        self.charge_neutral = charge_neutral
        self.min_validity = min_validity
        self.max_iter = max_iter
        self.tol = tol
        self.initial_step = initial_step
        self.noise_std_V = noise_std_V
        self.temperature_degC = temperature_degC
        self.hysteresis_start = hysteresis_start
        self.seed = seed

    def fit(
        self,
        model: LmnCellModel,
        lower_A: np.ndarray,
        upper_A: np.ndarray,
        soc_start: float,
        initial_A: np.ndarray | None = None,
    ) -> DOptimalDesign:
        """Optimise the current profile between ``lower_A`` and ``upper_A`` (eq. 2.16, 2.23)."""
        lower = np.asarray(lower_A, float)
        upper = np.asarray(upper_A, float)
        if lower.ndim != 1 or lower.shape != upper.shape or np.any(upper < lower):
            raise ValueError(
                f"bounds: expected equal 1-D shapes with lower <= upper, got {lower.shape}, "
                f"{upper.shape}"
            )
        if initial_A is None:
            rng = np.random.default_rng(self.seed)
            u = rng.uniform(lower, upper)
        else:
            u = np.asarray(initial_A, float)
            if u.shape != lower.shape:
                raise ValueError(f"initial_A: expected shape {lower.shape}, got {u.shape}")
            u = np.clip(u, lower, upper)

        phi = sensitivities(model, u, soc_start, self.temperature_degC, self.hysteresis_start).phi
        active = np.flatnonzero(phi.mean(axis=0) > self.min_validity)

        if self.charge_neutral:
            u = project_charge_neutral(u, lower, upper)

        def project(x: np.ndarray) -> np.ndarray:
            if self.charge_neutral:
                return project_charge_neutral(x, lower, upper)
            return np.clip(x, lower, upper)

        def evaluate(x: np.ndarray, grad: bool) -> tuple[float, np.ndarray | None]:
            return log_det_and_gradient(
                model,
                x,
                soc_start,
                self.temperature_degC,
                self.hysteresis_start,
                None,
                self.noise_std_V,
                gradient=grad,
                active=active,
                prior_information=self.prior_information,
            )

        value, g = evaluate(u, True)
        if g is None:
            raise ValueError("DOptimalDesign: the FIM of the start signal is singular")
        self.initial_log_det_ = value
        history = [value]
        eta = self.initial_step * float(np.mean(upper - lower)) / max(np.max(np.abs(g)), 1e-300)
        n_iter = 0
        while n_iter < int(self.max_iter):
            improved = False
            for _ in range(30):  # adaptive step: halve until the step improves J_D
                trial = project(u + eta * g)  # eq. 2.23 with the projection
                if np.array_equal(trial, u):
                    break
                trial_value, _ = evaluate(trial, False)
                if trial_value > value + self.tol:
                    improved = True
                    break
                eta *= 0.5
            if not improved:
                break
            u = trial
            n_iter += 1
            value, g_new = evaluate(u, True)
            history.append(value)
            if g_new is None:  # not expected: the improved design's FIM is regular; stop there
                break
            g = g_new
            eta *= 1.5
        self.active_models_ = active
        self.current_A_ = u
        self.log_det_ = value
        self.n_iter_ = n_iter
        self.history_ = history
        return self


def project_charge_neutral(v: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Euclidean projection of ``v`` onto ``{lower <= u <= upper, Σ u = 0}``.

    The projection is ``clip(v - λ, lower, upper)`` with the scalar ``λ`` that makes the sum
    zero (the sum falls monotonically in ``λ``): found by bisection.
    """
    if lower.sum() > 0.0 or upper.sum() < 0.0:
        raise ValueError(
            f"charge_neutral: expected Σ lower <= 0 <= Σ upper, got {lower.sum():g}, "
            f"{upper.sum():g}"
        )
    lo = float(np.min(v - upper))
    hi = float(np.max(v - lower))
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if np.clip(v - mid, lower, upper).sum() > 0.0:
            lo = mid
        else:
            hi = mid
    return np.clip(v - 0.5 * (lo + hi), lower, upper)
