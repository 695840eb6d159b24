"""Model error metrics of eq. 3.1: MSE, NRMSE, maximum and mean absolute error.

NRMSE follows the dissertation: the root mean squared error normalised by the range of the
measured output, ``max(y) - min(y)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["error_metrics", "max_abs_error", "mean_abs_error", "mse", "nrmse"]


def _pair(y_true: ArrayLike, y_pred: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    y = np.asarray(y_true, dtype=float)
    y_hat = np.asarray(y_pred, dtype=float)
    if y.ndim != 1 or y_hat.shape != y.shape:
        raise ValueError(
            f"expected two 1-D arrays of equal length, got shapes {y.shape} and {y_hat.shape}"
        )
    if y.size == 0:
        raise ValueError("expected at least one sample, got none")
    return y, y_hat


def mse(y_true: ArrayLike, y_pred: ArrayLike) -> float:
    """Mean squared error, in the output's unit squared."""
    y, y_hat = _pair(y_true, y_pred)
    return float(np.mean((y - y_hat) ** 2))


def nrmse(y_true: ArrayLike, y_pred: ArrayLike) -> float:
    r"""Normalised root mean squared error (eq. 3.1).

    .. math::
        \mathrm{NRMSE} = \frac{\sqrt{\frac{1}{N}\sum_k (y_k - \hat y_k)^2}}{\max y - \min y}
    """
    y, y_hat = _pair(y_true, y_pred)
    span = float(np.max(y) - np.min(y))
    if span <= 0.0:
        raise ValueError("NRMSE is undefined for a constant measured output (max(y) == min(y))")
    return float(np.sqrt(np.mean((y - y_hat) ** 2)) / span)


def max_abs_error(y_true: ArrayLike, y_pred: ArrayLike) -> float:
    """Largest absolute error, in the output's unit."""
    y, y_hat = _pair(y_true, y_pred)
    return float(np.max(np.abs(y - y_hat)))


def mean_abs_error(y_true: ArrayLike, y_pred: ArrayLike) -> float:
    """Mean absolute error, in the output's unit (the dissertation's 'average error')."""
    y, y_hat = _pair(y_true, y_pred)
    return float(np.mean(np.abs(y - y_hat)))


def error_metrics(y_true: ArrayLike, y_pred: ArrayLike) -> dict[str, float]:
    """All four metrics as a dict: ``mse``, ``nrmse``, ``max_abs``, ``mean_abs``."""
    return {
        "mse": mse(y_true, y_pred),
        "nrmse": nrmse(y_true, y_pred),
        "max_abs": max_abs_error(y_true, y_pred),
        "mean_abs": mean_abs_error(y_true, y_pred),
    }
