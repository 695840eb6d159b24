"""The slave MPC's per-sample vector arithmetic (eq. 4.35, 4.40, 4.44), compiled with numba.

Every 10 ms the slave assembles ``v = [x_s; ΔZ; ω_dmd; u_dmd − u(k−1); 1]`` (the vector its
constant matrix ``[G 0; 0 ρ_1; S 0]`` turns into ``q`` and the free speed) and the bounds
``γ_s`` of eq. 4.44 from a few floats and arrays of 25 to 50 entries. In numpy that is a dozen
ufunc calls of about a microsecond each, nearly all of it call overhead; one compiled call does
the same IEEE operations (subtractions, minima, maxima: the same numbers) in about one. The
functions are written for speed, not for reuse: :func:`nrmm.control.mpc.slave.slave_step` and
:func:`nrmm.control.mpc.constraints.constraint_vectors` are the documented interface.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["fill_state_vector", "fill_window_bounds"]


@njit(cache=True)
def fill_state_vector(
    v: np.ndarray,
    x: np.ndarray,
    x_prev: np.ndarray,
    load_increment_Nm: float,
    predicted_increments_Nm: np.ndarray,
    tail: tuple[float, float, float],
) -> None:
    """``v = [x − x_prev; x[0]; Δz(k); ΔZ_LP or 0; tail; 1]`` in place (eq. 4.35, 4.40).

    ``v`` has ``4 + n_p + 4`` entries; ``predicted_increments_Nm`` holds Δz(k+1..k+n_p−1) or
    is empty (persistence: the load stays); ``tail = (ω_dmd, T_ice,dmd − u_0, T_isg,dmd − u_1)``.
    """
    n_p = v.shape[0] - 8
    for i in range(3):
        v[i] = x[i] - x_prev[i]  # Δx_d(k)
    v[3] = x[0]  # y(k)
    v[4] = load_increment_Nm
    if predicted_increments_Nm.shape[0] == 0:
        for i in range(5, 4 + n_p):
            v[i] = 0.0
    else:
        for i in range(5, 4 + n_p):
            v[i] = predicted_increments_Nm[i - 5]
    v[4 + n_p] = tail[0]
    v[5 + n_p] = tail[1]
    v[6 + n_p] = tail[2]
    v[7 + n_p] = 1.0  # carries the slack's linear cost into q


@njit(cache=True)
def fill_window_bounds(
    low: np.ndarray,
    high: np.ndarray,
    reach_lo: np.ndarray,
    reach_hi: np.ndarray,
    free_speed: np.ndarray,
    window: tuple[float, float, float, float],
    speed_min_rad_s: float,
    speed_max_rad_s: float,
) -> None:
    """The rows of ``γ_s`` (eq. 4.44) in place: reachable input windows minus u(k−1), then the
    soft speed rows ``ω_min − ω_free ≤ M ΔU + ε`` and ``M ΔU − ε ≤ ω_max − ω_free``.

    ``window = (ice_min − u_0, isg_min − u_1, ice_max − u_0, isg_max − u_1)``; ``reach_lo``,
    ``reach_hi`` (n_c × 2) as :class:`nrmm.control.mpc.constraints.RateBounds` holds them.
    """
    n_c = reach_hi.shape[0]
    for i in range(n_c):
        # np.minimum/np.maximum, not min/max: a NaN limit stays NaN (the QP adapter rejects it)
        low[2 * i] = np.minimum(window[0], reach_hi[i, 0])
        low[2 * i + 1] = np.minimum(window[1], reach_hi[i, 1])
        high[2 * i] = np.maximum(window[2], reach_lo[i, 0])
        high[2 * i + 1] = np.maximum(window[3], reach_lo[i, 1])
    n, n_y = 2 * n_c, free_speed.shape[0]
    for j in range(n_y):
        low[n + j] = speed_min_rad_s - free_speed[j]
        high[n + j] = np.inf
        low[n + n_y + j] = -np.inf
        high[n + n_y + j] = speed_max_rad_s - free_speed[j]
