"""Rank check of the LMN regressor at fit time: name the columns that are linear combinations.

A regressor column that is an exact linear combination of others (e.g. the lags of an input
that is itself a linear filter of another input's history) makes the least-squares problem
singular; the fit would return arbitrary, cancelling coefficients and undefined parameter
variances. :func:`dependent_columns` takes the R factor of a QR decomposition of the stacked
regressor (accumulated block by block, so the matrix is never copied whole) and, in regressor
order, reports every column whose residual after projection on the earlier independent columns
is below ``tolerance`` relative to its own norm.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

__all__ = ["RankDeficientRegressor", "check_regressor_rank", "dependent_columns", "r_factor"]

DEFAULT_TOLERANCE = 1e-9


class RankDeficientRegressor(ValueError):
    """The regressor has linearly dependent columns (the message names them)."""


def r_factor(blocks: Iterable[np.ndarray]) -> np.ndarray:
    """The R factor of the QR decomposition of the row-stacked ``blocks`` (p × p)."""
    r: np.ndarray | None = None
    for block in blocks:
        stacked = block if r is None else np.vstack([r, block])
        r = _triangular(stacked)
    if r is None:
        raise ValueError("r_factor: expected at least one block")
    return r


def dependent_columns(
    r: np.ndarray, names: Sequence[str], tolerance: float = DEFAULT_TOLERANCE
) -> list[tuple[str, list[tuple[str, float]]]]:
    """Dependent columns and, for each, the earlier columns it combines (name, coefficient).

    A column ``c`` is dependent when ``|R_cc| < tolerance · ‖x_c‖`` (``‖x_c‖`` from column ``c``
    of R). Its combination is solved on the independent columns before it; coefficients are
    scaled to unit column norms and those below 1e-6 are left out.
    """
    r = np.asarray(r, float)
    p = r.shape[1]
    if len(names) != p:
        raise ValueError(f"names: expected {p} names, got {len(names)}")
    norms = np.linalg.norm(r, axis=0)
    independent: list[int] = []
    out: list[tuple[str, list[tuple[str, float]]]] = []
    for c in range(p):
        if norms[c] == 0.0:
            out.append((names[c], []))
            continue
        # residual of column c after the independent columns before it: re-triangularise
        sub = r[: c + 1][:, [*independent, c]]
        tri = _triangular(sub)
        if abs(tri[-1, -1]) < tolerance * norms[c]:
            coef = np.linalg.solve(tri[:-1, :-1], tri[:-1, -1]) if independent else np.array([])
            scaled = coef * norms[independent] / norms[c]
            parts = [
                (names[j], float(s))
                for j, s in zip(independent, scaled, strict=True)
                if abs(s) > 1e-6
            ]
            out.append((names[c], parts))
        else:
            independent.append(c)
    return out


def _triangular(matrix: np.ndarray) -> np.ndarray:
    from scipy.linalg import qr

    return np.asarray(qr(matrix, mode="r")[0])[: matrix.shape[1]]


def check_regressor_rank(
    blocks: Iterable[np.ndarray], names: Sequence[str], tolerance: float = DEFAULT_TOLERANCE
) -> None:
    """Raise :class:`RankDeficientRegressor` naming the dependent columns, if there are any."""
    found = dependent_columns(r_factor(blocks), names, tolerance)
    if not found:
        return
    lines = []
    for name, parts in found:
        combo = " + ".join(f"{s:.3g}·{n}" for n, s in parts[:12]) or "zero"
        more = f" (+{len(parts) - 12} more)" if len(parts) > 12 else ""
        lines.append(f"{name} = {combo}{more}")
    raise RankDeficientRegressor(
        f"the regressor is rank-deficient: {len(found)} column(s) are linear combinations of "
        f"earlier ones (in unit-norm columns): {'; '.join(lines)}. Lower the order of those "
        "inputs or drop them from the input space"
    )
