r"""Battery module models Σ1..Σ4 on an LMN cell model (section 2.5.2, eq. 2.25-2.30).

The cell model sees the cell current ``I_cell = I_module / p`` (eq. 2.26) and the module SoC;
the module voltage is ``n`` series cell voltages plus the module terms:

==========  ==================================================================  ==========
model       module voltage                                                      eq.
==========  ==================================================================  ==========
``sigma1``  ``n V_cell``                                                        2.25
``sigma2``  ``n V_cell + R I``                                                  2.27
``sigma3``  ``n V_cell + R I + V_off``                                          2.28
``sigma4``  ``n V_cell + R± I + V_off±`` (``+`` for ``I > 0``, ``−`` else)      2.29-2.30
==========  ==================================================================  ==========

Sign (docs/conventions.md): the current is positive on charge, so a connection resistance raises
the voltage by ``+R I`` with ``R > 0``; the dissertation writes ``−R I`` with its module current
positive in discharge (the physics wins). ``+`` of Σ4 is the charging branch.

Identification (:meth:`ModuleModel.fit`): the cell model runs free on the cell current, and
the residual ``V_module − n V_cell`` is fitted by ordinary least squares in ``R`` (and
``V_off``, per current sign for Σ4). The cell model's first outputs are initialised from the
measured module voltage with the module terms removed; the fit is repeated twice, each time
with the initial condition from the previous estimate, so the start transient does not bias it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["MODULE_MODELS", "ModuleModel"]

MODULE_MODELS = ("sigma1", "sigma2", "sigma3", "sigma4")


class ModuleModel:
    """Module model Σ1..Σ4 built on a fitted LMN cell model.

    Parameters
    ----------
    cell_model
        A fitted :class:`~nrmm.battery.models.cell.LmnCellModel` (or anything with ``simulate(table,
        y_init)`` and ``warmup_samples``).
    n_series, n_parallel
        ``n_cells`` and ``p_cells`` of eq. 2.25-2.26.
    kind
        ``"sigma1"`` .. ``"sigma4"``.
    """

    def __init__(self, cell_model: Any, n_series: int, n_parallel: int, kind: str = "sigma3"):
        self.cell_model = cell_model
        self.n_series = n_series
        self.n_parallel = n_parallel
        self.kind = kind

    def fit(self, tables: pd.DataFrame | Sequence[pd.DataFrame]) -> ModuleModel:
        """Identify ``R`` and ``V_off`` (per Σ) from module measurement tables."""
        self._check()
        tables = [tables] if isinstance(tables, pd.DataFrame) else list(tables)
        if not tables:
            raise ValueError("expected at least one module measurement table, got none")
        self.resistance_ohm_ = np.zeros(2)  # [charge (I > 0), discharge (I <= 0)]
        self.offset_V_ = np.zeros(2)
        if self.kind == "sigma1":
            return self
        for _ in range(3):  # later passes start the cell model from the previous estimate
            rows, targets = [], []
            for table in tables:
                current = table["current_A"].to_numpy(float)
                residual = table["voltage_V"].to_numpy(float) - self.series_voltage(table)
                keep = slice(self.cell_model.warmup_samples, None)
                rows.append(self._design(current)[keep])
                targets.append(residual[keep])
            design, target = np.vstack(rows), np.concatenate(targets)
            coef, *_ = np.linalg.lstsq(design, target, rcond=None)
            self._set(coef)
        return self

    def series_voltage(self, table: pd.DataFrame) -> np.ndarray:
        """``n V_cell`` for the module current of ``table`` (eq. 2.25-2.26)."""
        self._check()
        lag = self.cell_model.warmup_samples
        module_terms = self._module_terms(table["current_A"].to_numpy(float)[:lag])
        y_init = (table["voltage_V"].to_numpy(float)[:lag] - module_terms) / self.n_series
        cell = self.cell_table(table)
        return self.n_series * self.cell_model.simulate(cell, y_init)

    def simulate(self, table: pd.DataFrame) -> np.ndarray:
        """Module voltage in V (free run)."""
        if not hasattr(self, "resistance_ohm_"):
            raise ValueError("ModuleModel: not fitted yet (call fit)")
        return self.series_voltage(table) + self._module_terms(table["current_A"].to_numpy(float))

    def cell_table(self, table: pd.DataFrame) -> pd.DataFrame:
        """The table one cell sees: ``I_cell = I_module / p`` (eq. 2.26), ``V_module / n``."""
        missing = [c for c in ("time_s", "current_A", "voltage_V") if c not in table.columns]
        if missing:
            raise ValueError(f"expected column(s) {missing}; the table has {list(table.columns)}")
        cell = table.copy()
        cell.attrs = dict(table.attrs)
        cell["current_A"] = table["current_A"].to_numpy(float) / self.n_parallel
        cell["voltage_V"] = table["voltage_V"].to_numpy(float) / self.n_series
        if "capacity_Ah" in table.attrs:
            cell.attrs["capacity_Ah"] = float(table.attrs["capacity_Ah"]) / self.n_parallel
        return cell

    def parameters(self) -> dict[str, Any]:
        """The identified module terms (JSON form)."""
        if not hasattr(self, "resistance_ohm_"):
            raise ValueError("ModuleModel: not fitted yet (call fit)")
        out: dict[str, Any] = {"kind": self.kind, "n_series": self.n_series}
        out["n_parallel"] = self.n_parallel
        if self.kind == "sigma4":
            out.update(
                resistance_charge_ohm=float(self.resistance_ohm_[0]),
                resistance_discharge_ohm=float(self.resistance_ohm_[1]),
                offset_charge_V=float(self.offset_V_[0]),
                offset_discharge_V=float(self.offset_V_[1]),
            )
        else:
            out.update(resistance_ohm=float(self.resistance_ohm_[0]))
            out.update(offset_V=float(self.offset_V_[0]))
        return out

    # -- helpers ---------------------------------------------------------------------------
    def _design(self, current: np.ndarray) -> np.ndarray:
        if self.kind == "sigma2":
            return current[:, None]  # eq. 2.27
        if self.kind == "sigma3":
            return np.column_stack([current, np.ones_like(current)])  # eq. 2.28
        charge = (current > 0.0).astype(float)  # eq. 2.30
        return np.column_stack([charge * current, (1 - charge) * current, charge, 1 - charge])

    def _set(self, coef: np.ndarray) -> None:
        if self.kind == "sigma2":
            self.resistance_ohm_ = np.full(2, coef[0])
        elif self.kind == "sigma3":
            self.resistance_ohm_, self.offset_V_ = np.full(2, coef[0]), np.full(2, coef[1])
        else:
            self.resistance_ohm_, self.offset_V_ = coef[:2].copy(), coef[2:].copy()

    def _module_terms(self, current: np.ndarray) -> np.ndarray:
        if not hasattr(self, "resistance_ohm_"):
            return np.zeros_like(current)
        branch = np.where(current > 0.0, 0, 1)
        return self.resistance_ohm_[branch] * current + self.offset_V_[branch]

    def _check(self) -> None:
        if self.kind not in MODULE_MODELS:
            raise ValueError(f"kind: expected one of {MODULE_MODELS}, got {self.kind!r}")
        for name in ("n_series", "n_parallel"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"{name}: expected an integer >= 1, got {value!r}")
