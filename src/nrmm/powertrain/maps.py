"""Precomputed interpolation on rectilinear grids: characteristic curves and maps.

Both classes are built once from arrays and then evaluated many times, either on whole arrays
(one vectorised pass over a run) or on Python floats inside the 10 ms loop (a bisection and four
multiplications, no object built per call). Outside the grid the value at the nearest edge is held
(documented clamping, never extrapolation). At grid points the value equals the data exactly.
Also here: reading the CSV maps shipped as package data.
"""

from __future__ import annotations

from bisect import bisect_right
from importlib import resources

import numpy as np
import pandas as pd

__all__ = ["Curve", "GridMap", "clip", "read_package_csv"]


def clip(values: np.ndarray, low: np.ndarray | float, high: np.ndarray | float) -> np.ndarray:
    """``np.clip`` (NaN stays NaN) without its per-call overhead, for loops that call it often."""
    return np.minimum(np.maximum(values, low), high)


def read_package_csv(folder: str, name: str) -> pd.DataFrame:
    """Read ``nrmm/data/<folder>/<name>`` (the engine and ISG maps shipped with the package)."""
    resource = resources.files("nrmm") / "data" / folder / name
    with resources.as_file(resource) as path:
        if not path.exists():
            raise ValueError(f"package data file nrmm/data/{folder}/{name} is missing")
        return pd.read_csv(path)


def _check_axis(name: str, axis: np.ndarray) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    if axis.ndim != 1 or axis.size < 2:
        raise ValueError(f"{name}: expected a 1-D axis with >= 2 points, got shape {axis.shape}")
    if not np.all(np.diff(axis) > 0):
        raise ValueError(f"{name}: expected strictly increasing values")
    return axis


class Curve:
    """Piecewise-linear curve y(x) on a strictly increasing axis, edge values held outside.

    Parameters
    ----------
    x, y : array_like
        Axis and values, 1-D of equal length.
    """

    def __init__(self, x: np.ndarray, y: np.ndarray) -> None:
        self.x = _check_axis("Curve.x", x)
        self.y = np.asarray(y, dtype=float)
        if self.y.shape != self.x.shape:
            raise ValueError(f"Curve.y: expected shape {self.x.shape}, got {self.y.shape}")
        self._xs = self.x.tolist()
        self._ys = self.y.tolist()
        self._n = len(self._xs)

    def __call__(self, x: np.ndarray | float) -> np.ndarray:
        """Evaluate on an array (vectorised)."""
        return np.interp(np.asarray(x, dtype=float), self.x, self.y)

    def scalar(self, x: float) -> float:
        """Evaluate at one float (fast path for the time-step loop)."""
        xs = self._xs
        i = bisect_right(xs, x) - 1
        if i < 0:
            return self._ys[0]
        if i >= self._n - 1:
            return self._ys[-1]
        x0 = xs[i]
        w = (x - x0) / (xs[i + 1] - x0)
        return self._ys[i] + w * (self._ys[i + 1] - self._ys[i])


class GridMap:
    """Bilinear map z(x, y) on a rectilinear grid, edge values held outside.

    Parameters
    ----------
    x : array_like, shape (n_x,)
        First axis (speed, rad/s), strictly increasing.
    y : array_like, shape (n_y,)
        Second axis (torque, N·m), strictly increasing.
    z : array_like, shape (n_x, n_y)
        Values on the grid.
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> None:
        self.x = _check_axis("GridMap.x", x)
        self.y = _check_axis("GridMap.y", y)
        self.z = np.asarray(z, dtype=float)
        if self.z.shape != (self.x.size, self.y.size):
            raise ValueError(
                f"GridMap.z: expected shape {(self.x.size, self.y.size)}, got {self.z.shape}"
            )
        if not np.all(np.isfinite(self.z)):
            raise ValueError("GridMap.z: expected finite values")
        self._xs = self.x.tolist()
        self._ys = self.y.tolist()
        self._zs = self.z.tolist()

    @classmethod
    def from_long_table(cls, table: pd.DataFrame, x: str, y: str, z: str) -> GridMap:
        """Build from a long table with one row per grid point (the CSV layout of the maps)."""
        for column in (x, y, z):
            if column not in table.columns:
                raise ValueError(
                    f"map table: expected column {column!r}, got {list(table.columns)}"
                )
        wide = table.pivot(index=x, columns=y, values=z)
        if wide.isna().any().any():
            raise ValueError(f"map table: column {z!r} does not fill the {x} x {y} grid")
        return cls(wide.index.to_numpy(), wide.columns.to_numpy(), wide.to_numpy())

    def _locate(self, axis: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        clipped = clip(values, axis[0], axis[-1])
        i = clip(np.searchsorted(axis, clipped, side="right") - 1, 0, axis.size - 2)
        w = (clipped - axis[i]) / (axis[i + 1] - axis[i])
        return i, w

    def __call__(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Evaluate on arrays (broadcast against each other), vectorised."""
        xb, yb = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        i, wx = self._locate(self.x, xb)
        j, wy = self._locate(self.y, yb)
        z = self.z
        return (1.0 - wx) * ((1.0 - wy) * z[i, j] + wy * z[i, j + 1]) + wx * (
            (1.0 - wy) * z[i + 1, j] + wy * z[i + 1, j + 1]
        )

    def at_y_nodes(self, x: np.ndarray) -> np.ndarray:
        """``z(x, y_j)`` for every node ``y_j`` of the second axis, shape ``(n_y, x.size)``:
        with it, ``z(x, y)`` at any one ``y`` is a linear interpolation between two rows
        (:meth:`y_segment`), the same bilinear map."""
        x = np.asarray(x, dtype=float)
        return self(x[None, :], self.y[:, None])

    def y_segment(self, y: float) -> tuple[int, float]:
        """``(j, w)``: ``y`` lies ``w`` of the way from node ``j`` to ``j + 1`` (held outside;
        NaN gives a NaN weight, as the array evaluation gives NaN)."""
        ys = self._ys
        if y != y:  # NaN
            return 0, y
        if y <= ys[0]:
            return 0, 0.0
        if y >= ys[-1]:
            return len(ys) - 2, 1.0
        j = bisect_right(ys, y) - 1
        return j, (y - ys[j]) / (ys[j + 1] - ys[j])

    def scalar(self, x: float, y: float) -> float:
        """Evaluate at one point given as floats (fast path for the time-step loop)."""
        xs, ys, zs = self._xs, self._ys, self._zs
        if x <= xs[0]:
            i, wx = 0, 0.0
        elif x >= xs[-1]:
            i, wx = len(xs) - 2, 1.0
        else:
            i = bisect_right(xs, x) - 1
            wx = (x - xs[i]) / (xs[i + 1] - xs[i])
        if y <= ys[0]:
            j, wy = 0, 0.0
        elif y >= ys[-1]:
            j, wy = len(ys) - 2, 1.0
        else:
            j = bisect_right(ys, y) - 1
            wy = (y - ys[j]) / (ys[j + 1] - ys[j])
        r0, r1 = zs[i], zs[i + 1]
        return (1.0 - wx) * ((1.0 - wy) * r0[j] + wy * r0[j + 1]) + wx * (
            (1.0 - wy) * r1[j] + wy * r1[j + 1]
        )
