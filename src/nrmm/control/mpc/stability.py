r"""The slave's terminal set and its N-step admissible set (section 4.3.4, Fig. 4.4).

Around a speed demand ``ω_dmd`` at constant load the slave's augmented model (eq. 4.35) in the
deviation state ``x̃ = x_s − [0 0 0 ω_dmd]`` is ``x̃(k+1) = A_s x̃(k) + B_s Δu(k)``. Its
constraints (eq. 4.44) act on the moves and on the set-point levels, so the state here is
``z = [x̃; ũ]`` with ``ũ`` the previous set-points' deviation from an equilibrium's
(``ũ(k+1) = ũ(k) + Δu(k)``): the rate window ``Δu_min ≤ Δu ≤ Δu_max`` (the phlegmatisation
limit and the ISG slew rate), the set-point windows ``u_min ≤ u ≤ u_max`` (engine and ISG
torque limits at ω_dmd) and the speed window ``ω_min ≤ ω ≤ ω_max``.

* **Terminal set** ``X_f`` (Gilbert and Tan, 1991, the dissertation's [43]): the maximal
  positively invariant set of the terminal law ``Δu = −K_s x̃`` (eq. 4.39) inside the
  constraints, ``{z : H A_cl^k z ≤ h, k = 0 … k*}``, where ``k*`` is the first ``k`` after
  which the next step's constraints are all redundant (one LP per row).
* **N-step admissible set** ``X_N`` (Keerthi and Gilbert, the dissertation's [78]): the states
  from which some admissible moves ``Δu(0) … Δu(N−1)`` reach ``X_f`` at step ``N``. Its
  H-representation is a projection; membership is one LP in the moves
  (:meth:`AdmissibleSets.in_admissible_set`), which is all a figure or a check needs.

Written by hand on SciPy's ``linprog`` (HiGHS): both algorithms are a handful of LPs, and the
Python polytope packages add little over that for a 4-state system.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog

__all__ = ["AdmissibleSets", "Polytope", "maximal_admissible_set", "slave_admissible_sets"]

_TOL = 1e-9


@dataclass(frozen=True)
class Polytope:
    """``{x : H x ≤ h}``."""

    H: np.ndarray
    h: np.ndarray

    def contains(self, x: np.ndarray, tol: float = _TOL) -> np.ndarray:
        """Whether each row of ``x`` (or the one point ``x``) lies inside."""
        points = np.atleast_2d(np.asarray(x, float))
        inside = np.all(points @ self.H.T <= self.h + tol * (1.0 + np.abs(self.h)), axis=1)
        return inside if np.ndim(x) > 1 else inside[0]


def _max_over(H: np.ndarray, h: np.ndarray, row: np.ndarray) -> float:
    """``max row·x`` over ``H x ≤ h`` (inf if unbounded); the dual simplex, then the interior
    point method if the first reports numerical trouble."""
    for method in ("highs-ds", "highs-ipm"):
        res = linprog(-row, A_ub=H, b_ub=h, bounds=(None, None), method=method)
        if res.status == 3:
            return np.inf
        if res.status == 0:
            return float(-res.fun)
    raise ValueError(f"maximal admissible set: LP failed ({res.message})")


def _normalised(H: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows scaled to unit norm (the same half-spaces): a non-normal ``A_cl`` makes
    ``H A_cl^k`` grow by orders of magnitude before it decays, which the LP solver does not
    take well. Rows that vanish hold everywhere (their bound is positive) and are dropped."""
    norms = np.linalg.norm(H, axis=1)
    keep = norms > 1e-12 * max(1.0, float(norms.max(initial=0.0)))
    return H[keep] / norms[keep, None], h[keep] / norms[keep]


def maximal_admissible_set(
    A_cl: np.ndarray,
    H: np.ndarray,
    h: np.ndarray,
    invariant: tuple[np.ndarray, np.ndarray] | None = None,
    max_steps: int = 1000,
) -> tuple[Polytope, int]:
    """Gilbert and Tan's maximal output admissible set of ``x⁺ = A_cl x`` under ``H x ≤ h``
    and the number of steps ``k*`` that determine it.

    ``A_cl`` must be asymptotically stable, or its modes on the unit circle pinned by
    ``invariant``: rows ``G x ≤ g`` of quantities that the dynamics leave unchanged
    (``G A_cl = G``), which then hold at every step if they hold at the first (Gilbert and
    Tan's steady-state constraint; tighten ``g`` slightly inside the limits so that ``k*`` is
    finite). The origin must lie strictly inside (``h > 0``) and ``{H x ≤ h}`` should be
    bounded (as the slave's windows are): for an unbounded set of random rows the LPs can fail
    numerically. ValueError otherwise, or beyond ``max_steps``.
    """
    A_cl, H, h = (np.asarray(a, float) for a in (A_cl, H, h))
    if invariant is None and np.max(np.abs(np.linalg.eigvals(A_cl))) >= 1.0:
        raise ValueError("maximal admissible set: A_cl is not asymptotically stable")
    if not np.all(h > 0.0):
        raise ValueError("maximal admissible set: expected the origin strictly inside (h > 0)")
    rows, bounds = [H], [h]
    if invariant is not None:
        G, g = (np.asarray(a, float) for a in invariant)
        if not np.allclose(G @ A_cl, G, atol=1e-9 * (1.0 + np.abs(G).max())):
            raise ValueError("maximal admissible set: the invariant rows change along A_cl")
        rows.append(G)
        bounds.append(g)
    power = A_cl.copy()
    for k in range(1, max_steps + 1):
        H_all, h_all = np.vstack(rows), np.concatenate(bounds)
        step, step_h = _normalised(H @ power, h)
        binding = [_max_over(H_all, h_all, r) > b + _TOL * (1.0 + abs(b))
                   for r, b in zip(step, step_h, strict=True)]  # fmt: skip
        if not any(binding):
            return Polytope(H_all, h_all), k - 1
        rows.append(step[binding])  # the redundant rows add nothing but LP work
        bounds.append(step_h[binding])
        power = A_cl @ power
    raise ValueError(f"maximal admissible set: not determined within {max_steps} steps")


@dataclass(frozen=True)
class AdmissibleSets:
    """``X_f`` and the data of ``X_N`` for one operating point of the slave, in the state
    ``z = [x̃ (4); ũ (2)]``: the augmented deviation state and the previous set-points'
    deviation from the equilibrium's."""

    terminal: Polytope
    determined_after: int  # k* of the terminal set
    A: np.ndarray  # z⁺ = A z + B Δu
    B: np.ndarray
    K: np.ndarray  # the terminal law Δu = −K z
    move_low: np.ndarray  # Δu_min
    move_high: np.ndarray  # Δu_max
    outputs: np.ndarray  # C: the constrained outputs C z (speed error, set-point deviations)
    output_low: np.ndarray
    output_high: np.ndarray
    steps: int  # N

    def in_admissible_set(self, z: np.ndarray) -> tuple[bool, np.ndarray | None]:
        """Whether ``z`` lies in ``X_N``, and admissible moves ``(N, m)`` that take it into
        ``X_f`` (None outside): every move in its window, every output of steps 1..N in its
        window, ``z(N)`` in ``X_f``."""
        n, m, N = self.A.shape[0], self.B.shape[1], self.steps
        z = np.asarray(z, float)
        free, gain = [z], [np.zeros((n, N * m))]  # z(k) = free_k + gain_k ΔU
        for k in range(N):
            nxt = self.A @ gain[-1]
            nxt[:, k * m : (k + 1) * m] += self.B
            gain.append(nxt)
            free.append(self.A @ free[-1])
        C = self.outputs
        rows = np.vstack([C @ gain[k] for k in range(1, N + 1)])
        out = np.concatenate([C @ free[k] for k in range(1, N + 1)])
        high, low = np.tile(self.output_high, N), np.tile(self.output_low, N)
        A_ub = np.vstack([rows, -rows, self.terminal.H @ gain[N]])
        b_ub = np.concatenate([high - out, out - low, self.terminal.h - self.terminal.H @ free[N]])
        bounds = list(zip(np.tile(self.move_low, N), np.tile(self.move_high, N), strict=True))
        res = linprog(np.zeros(N * m), A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
        if res.status != 0:
            return False, None
        return True, res.x.reshape(N, m)


def slave_admissible_sets(
    A_s: np.ndarray,
    B_s: np.ndarray,
    K_s: np.ndarray,
    move_window: tuple[tuple[float, float], tuple[float, float]],
    setpoint_window: tuple[tuple[float, float], tuple[float, float]],
    speed_window_rad_s: tuple[float, float],
    speed_demand_rad_s: float,
    steps: int = 25,
    limit_margin: float = 1e-3,
) -> AdmissibleSets:
    """``X_f`` and ``X_N`` of the slave around ``ω_dmd`` (module notes).

    ``move_window``: ``(Δu_min, Δu_max)`` per sample, N·m (each a pair ICE, ISG);
    ``setpoint_window``: ``(u_min − u*, u_max − u*)``, the set-point windows around the
    equilibrium's set-points; the speed window in rad/s. The terminal law leaves the set-points
    at a limit ``ũ_∞ = ũ − K_s (I − A_cl)⁻¹ x̃`` that the dynamics do not change; it is kept a
    fraction ``limit_margin`` inside its window, which makes ``X_f`` finitely determined.
    """
    (low, high), (u_low, u_high) = (
        tuple(np.asarray(v, float) for v in pair) for pair in (move_window, setpoint_window)
    )
    w_lo, w_hi = (float(w) - float(speed_demand_rad_s) for w in speed_window_rad_s)
    if not (
        np.all(low < 0.0) and np.all(high > 0.0) and np.all(u_low < 0.0) and np.all(u_high > 0.0)
        and w_lo < 0.0 < w_hi
    ):  # fmt: skip
        raise ValueError(
            "slave admissible sets: expected the equilibrium strictly inside every window, got "
            f"moves {low}..{high}, set-points {u_low}..{u_high}, speed window "
            f"{speed_window_rad_s} around the demand {speed_demand_rad_s}"
        )
    n, m = B_s.shape
    A = np.block([[A_s, np.zeros((n, m))], [np.zeros((m, n)), np.eye(m)]])
    B = np.vstack([B_s, np.eye(m)])
    K = np.hstack([K_s, np.zeros((m, m))])
    A_cl = A - B @ K
    outputs = np.zeros((1 + m, n + m))
    outputs[0, n - 1] = 1.0  # ω − ω_dmd, the augmented state's last entry
    outputs[1:, n:] = np.eye(m)
    out_low, out_high = np.concatenate([[w_lo], u_low]), np.concatenate([[w_hi], u_high])
    H = np.vstack([-K, K, outputs, -outputs])
    h = np.concatenate([high, -low, out_high, -out_low])
    settle = np.linalg.solve(np.eye(n) - (A_s - B_s @ K_s), np.eye(n))
    G = np.hstack([-K_s @ settle, np.eye(m)])  # ũ_∞
    shrink = 1.0 - float(limit_margin)
    invariant = (np.vstack([G, -G]), np.concatenate([shrink * u_high, -shrink * u_low]))
    terminal, k_star = maximal_admissible_set(A_cl, H, h, invariant)
    return AdmissibleSets(terminal, k_star, A, B, K, low, high, outputs, out_low, out_high,
                          int(steps))  # fmt: skip
