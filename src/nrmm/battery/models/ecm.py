r"""The baseline: a 2-RC equivalent-circuit model with SoC/temperature parameter tables (Fig. 2.2).

.. math::
    v(k) = V_0(s, T) + R_0(s, T)\, i(k-d) + R_1(s, T)\, x_1(k) + R_2(s, T)\, x_2(k),
    \qquad x_j(k) = \alpha_j x_j(k-1) + (1 - \alpha_j)\, i(k-d),\ \alpha_j = e^{-t_s/\tau_j}

``s`` is the coulomb-counted SoC (eq. 2.33), ``T`` the cell temperature, current positive when
charging (so the resistances are positive), ``d`` a dead time in samples. ``V_0``, ``R_0``,
``R_1``, ``R_2`` are tables on a SoC × temperature grid, interpolated bilinearly; ``x_j`` is the
RC voltage per ohm (the current low-passed with ``τ_j``), so ``R_j x_j`` is the RC voltage.

Identification (variable projection, scipy least squares): for fixed time constants the model
is linear in the four tables, solved by regularised least squares (a small second-difference
penalty keeps nodes with little data smooth); :func:`scipy.optimize.least_squares` adjusts
``log τ_1, log τ_2`` on the residual of that inner solution.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from nrmm.battery.models.features import coulomb_count

__all__ = ["Ecm2RcModel"]

TABLES = ("ocv_V", "r0_ohm", "r1_ohm", "r2_ohm")


class Ecm2RcModel:
    """2-RC equivalent-circuit cell model (``--structure ecm2rc``).

    Parameters
    ----------
    dt_s
        Sampling interval; default: the step of the first training table.
    capacity_Ah
        Capacity for coulomb counting; default: ``attrs["capacity_Ah"]`` of the tables.
    soc_nodes
        Number of equally spaced SoC grid nodes over the training range.
    temperature_nodes
        Temperature grid nodes in °C (default: 3 equally spaced over the training range, one
        node if it spans less than 1 K).
    current_delay
        Dead time ``d`` of the current in samples.
    tau_init_s
        Start values of ``τ_1, τ_2``.
    smoothing
        Weight of the second-difference penalty, relative to the number of samples.
    coulombic_efficiency
        ``η_cha`` of eq. 4.19; default (None): the tables' ``attrs["coulombic_efficiency"]``,
        else 0.99 (as :class:`~nrmm.battery.models.cell.LmnCellModel`); fitted:
        ``coulombic_efficiency_``.
    """

    kind = "ecm2rc"

    def __init__(
        self,
        dt_s: float | None = None,
        capacity_Ah: float | None = None,
        soc_nodes: int = 11,
        temperature_nodes: Sequence[float] | None = None,
        current_delay: int = 0,
        tau_init_s: tuple[float, float] = (2.0, 60.0),
        smoothing: float = 1e-4,
        coulombic_efficiency: float | None = None,
    ) -> None:
        self.dt_s = dt_s
        self.capacity_Ah = capacity_Ah
        self.soc_nodes = soc_nodes
        self.temperature_nodes = temperature_nodes
        self.current_delay = current_delay
        self.tau_init_s = tau_init_s
        self.smoothing = smoothing
        self.coulombic_efficiency = coulombic_efficiency

    def fit(self, tables: pd.DataFrame | Sequence[pd.DataFrame]) -> Ecm2RcModel:
        """Identify tables and time constants from contiguous, uniform measurement tables."""
        from scipy.optimize import least_squares

        from nrmm.battery.models.cell import (
            _as_list,
            _median_step,
            record_capacity_Ah,
            record_coulombic_efficiency,
        )
        from nrmm.battery.models.lmn import check_sampling

        tables = _as_list(tables)
        if int(self.current_delay) != self.current_delay or self.current_delay < 0:
            raise ValueError(f"current_delay: expected an integer >= 0, got {self.current_delay!r}")
        self.dt_s_ = float(self.dt_s) if self.dt_s is not None else _median_step(tables[0])
        for table in tables:
            check_sampling(table, self.dt_s_)
        self.capacity_Ah_ = float(
            self.capacity_Ah if self.capacity_Ah is not None else record_capacity_Ah(tables)
        )
        eta = self.coulombic_efficiency  # as LmnCellModel: given, the tables' or eq. 4.19's
        self.coulombic_efficiency_ = float(
            record_coulombic_efficiency(tables) if eta is None else eta
        )
        self.current_delay_ = int(self.current_delay)
        socs = [self._soc(t) for t in tables]
        s_all = np.concatenate(socs)
        t_all = np.concatenate([t["temperature_degC"].to_numpy(float) for t in tables])
        self.soc_grid_ = np.linspace(s_all.min(), s_all.max(), int(self.soc_nodes))
        if self.temperature_nodes is None:
            low, high = float(t_all.min()), float(t_all.max())
            # one node where the temperature hardly varies: its tables cannot be told apart
            self.temperature_grid_ = (
                np.linspace(low, high, 3) if high - low >= 1.0 else np.array([0.5 * (low + high)])
            )
        else:
            self.temperature_grid_ = np.sort(np.asarray(self.temperature_nodes, float))
        weights = _hat_weights(s_all, t_all, self.soc_grid_, self.temperature_grid_)
        currents = [self._current(t) for t in tables]
        i_all = np.concatenate(currents)
        v_all = np.concatenate([t["voltage_V"].to_numpy(float) for t in tables])
        penalty = self._penalty(v_all.size)

        def inner(log_tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            x1, x2 = (
                np.concatenate([_rc(i, self.dt_s_, np.exp(lt)) for i in currents]) for lt in log_tau
            )
            design = _design(weights, [np.ones_like(i_all), i_all, x1, x2])
            gram = (design.T @ design).toarray() + penalty
            coef = np.linalg.solve(gram, design.T @ v_all)
            return coef, design @ coef - v_all

        sol = least_squares(
            lambda p: inner(p)[1],
            np.log(np.asarray(self.tau_init_s, float)),
            diff_step=1e-3,
            xtol=1e-6,
            ftol=1e-8,
            max_nfev=60,
        )
        log_tau = np.sort(sol.x)
        coef, residual = inner(log_tau)
        self.tau1_s_, self.tau2_s_ = (float(v) for v in np.exp(log_tau))
        n_nodes = self.soc_grid_.size * self.temperature_grid_.size
        for n, name in enumerate(TABLES):
            block = coef[n * n_nodes : (n + 1) * n_nodes]
            setattr(self, f"{name}_", block.reshape(self.soc_grid_.size, -1))
        self.fit_info_ = {
            "n_samples": int(v_all.size),
            "rmse_V": float(np.sqrt(np.mean(residual**2))),
            "n_function_evaluations": int(sol.nfev),
            "status": int(sol.status),
        }
        return self

    def simulate(self, table: pd.DataFrame, y_init: np.ndarray | None = None) -> np.ndarray:
        """Cell voltage in V for the current and temperature of ``table`` (free run)."""
        from nrmm.battery.models.lmn import check_sampling

        self._check_fitted()
        check_sampling(table, self.dt_s_)
        s = self._soc(table)
        temp = table["temperature_degC"].to_numpy(float)
        i = self._current(table)
        w = _hat_weights(s, temp, self.soc_grid_, self.temperature_grid_)
        coef = np.concatenate([getattr(self, f"{n}_").ravel() for n in TABLES])
        signals = [
            np.ones_like(i),
            i,
            _rc(i, self.dt_s_, self.tau1_s_),
            _rc(i, self.dt_s_, self.tau2_s_),
        ]
        return _design(w, signals) @ coef

    @property
    def warmup_samples(self) -> int:
        """Samples excluded from the error (the dead time)."""
        return int(getattr(self, "current_delay_", self.current_delay))

    def parameters(self) -> dict[str, Any]:
        """The identified tables and time constants as plain lists (JSON form)."""
        self._check_fitted()
        return {
            "dt_s": self.dt_s_,
            "capacity_Ah": self.capacity_Ah_,
            "coulombic_efficiency": self.coulombic_efficiency_,
            "current_delay": self.current_delay_,
            "soc_grid": self.soc_grid_.tolist(),
            "temperature_grid_degC": self.temperature_grid_.tolist(),
            "tau1_s": self.tau1_s_,
            "tau2_s": self.tau2_s_,
            **{n: getattr(self, f"{n}_").tolist() for n in TABLES},
            "fit_info": dict(self.fit_info_),
        }

    @classmethod
    def from_parameters(cls, p: dict[str, Any]) -> Ecm2RcModel:
        """Inverse of :meth:`parameters` (validated; raises ValueError on bad content)."""
        try:
            model = cls(
                dt_s=float(p["dt_s"]),
                capacity_Ah=float(p["capacity_Ah"]),
                current_delay=int(p["current_delay"]),
                coulombic_efficiency=float(p["coulombic_efficiency"]),
            )
            model.dt_s_, model.capacity_Ah_ = float(p["dt_s"]), float(p["capacity_Ah"])
            model.coulombic_efficiency_ = float(p["coulombic_efficiency"])
            model.current_delay_ = int(p["current_delay"])
            model.soc_grid_ = np.asarray(p["soc_grid"], float)
            model.temperature_grid_ = np.asarray(p["temperature_grid_degC"], float)
            model.tau1_s_, model.tau2_s_ = float(p["tau1_s"]), float(p["tau2_s"])
            shape = (model.soc_grid_.size, model.temperature_grid_.size)
            for name in TABLES:
                table = np.asarray(p[name], float)
                if table.shape != shape or not np.isfinite(table).all():
                    raise ValueError(f"{name}: expected finite values of shape {shape}")
                setattr(model, f"{name}_", table)
            model.fit_info_ = dict(p.get("fit_info", {}))
        except (KeyError, TypeError) as err:
            raise ValueError(f"ecm2rc parameters: malformed ({err!r})") from None
        if not (
            model.dt_s_ > 0 and model.capacity_Ah_ > 0 and model.tau1_s_ > 0 and model.tau2_s_ > 0
        ):
            raise ValueError("ecm2rc parameters: expected positive dt_s, capacity_Ah and τ")
        return model

    # -- helpers ---------------------------------------------------------------------------
    def _soc(self, table: pd.DataFrame) -> np.ndarray:
        from nrmm.battery.models.cell import record_soc_start

        return coulomb_count(
            table["current_A"].to_numpy(float),
            self.dt_s_,
            self.capacity_Ah_,
            record_soc_start(table),
            self.coulombic_efficiency_,
        )

    def _current(self, table: pd.DataFrame) -> np.ndarray:
        i = table["current_A"].to_numpy(float)
        d = self.current_delay_
        return np.concatenate([np.full(d, i[0]), i[: i.size - d]]) if d else i

    def _penalty(self, n_samples: int) -> np.ndarray:
        ns, nt = self.soc_grid_.size, self.temperature_grid_.size
        blocks = []
        eye_t, eye_s = np.eye(nt), np.eye(ns)
        d_s = np.diff(eye_s, 2, axis=0) if ns > 2 else np.zeros((0, ns))
        d_t = np.diff(eye_t, 2, axis=0) if nt > 2 else np.zeros((0, nt))
        rough = np.kron(d_s, eye_t)
        rough = np.vstack([rough, np.kron(eye_s, d_t)]) if d_t.size else rough
        small = rough.T @ rough + 1e-6 * np.eye(ns * nt)
        for _ in TABLES:
            blocks.append(small)
        from scipy.linalg import block_diag

        return self.smoothing * n_samples * block_diag(*blocks)

    def _check_fitted(self) -> None:
        if not hasattr(self, "ocv_V_"):
            raise ValueError("Ecm2RcModel: not fitted yet (call fit or load a model file)")


def _rc(current: np.ndarray, dt_s: float, tau_s: float) -> np.ndarray:
    """``x(k) = α x(k-1) + (1-α) i(k)``, from rest: the RC voltage per ohm."""
    from scipy.signal import lfilter

    alpha = np.exp(-dt_s / tau_s)
    return lfilter([1.0 - alpha], [1.0, -alpha], current)


def _hat_weights(s: np.ndarray, t: np.ndarray, s_grid: np.ndarray, t_grid: np.ndarray):
    """Bilinear interpolation weights: (indices (N, 4), weights (N, 4)) into the flat grid."""

    def axis(x: np.ndarray, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if grid.size == 1:
            return np.zeros(x.size, int), np.zeros(x.size)
        j = np.clip(np.searchsorted(grid, x) - 1, 0, grid.size - 2)
        frac = np.clip((x - grid[j]) / (grid[j + 1] - grid[j]), 0.0, 1.0)
        return j, frac

    js, fs = axis(s, s_grid)
    jt, ft = axis(t, t_grid)
    nt = t_grid.size
    step_t = 1 if nt > 1 else 0
    idx = np.column_stack(
        [js * nt + jt, js * nt + jt + step_t, (js + 1) * nt + jt, (js + 1) * nt + jt + step_t]
    )
    w = np.column_stack([(1 - fs) * (1 - ft), (1 - fs) * ft, fs * (1 - ft), fs * ft])
    return idx, w, s_grid.size * nt


def _design(weights, signals: list[np.ndarray]):
    """Sparse design matrix: table ``n`` at node ``j`` multiplies ``signal_n`` by its weight."""
    from scipy.sparse import csr_matrix

    idx, w, n_nodes = weights
    n_samples = idx.shape[0]
    rows = np.repeat(np.arange(n_samples), 4 * len(signals))
    cols = np.concatenate([idx + n * n_nodes for n in range(len(signals))], axis=1)
    vals = np.concatenate([w * sig[:, None] for sig in signals], axis=1)
    return csr_matrix(
        (vals.ravel(), (rows, cols.ravel())), shape=(n_samples, n_nodes * len(signals))
    )
