r"""One cell of a feedback-free LMN, stepped sample by sample: the plant pack's cell voltage.

A network without output feedback (``n = 0``) whose current terms are all undelayed, such as the
``plantlfp`` structure (:data:`nrmm.battery.models.structures.PLANT_LFP`), is in physical units

.. math::
    V(k) = \sum_i \Phi_i(z(k)) \Big( c_i + b_i\,\mathrm{SoC}(k) + R_{0,i}\, I(k)
        + \sum_\tau R_{\tau,i}\, I_\tau(k) + g_i I_0 \operatorname{asinh}(I(k)/I_0) \Big),
    \qquad I_\tau(k) = \alpha_\tau I_\tau(k-1) + (1 - \alpha_\tau) I(k),
    \quad \alpha_\tau = e^{-t_s/\tau}

with ``z = [SoC, ϑ, hyst]`` (whichever of them the network partitions on) and the
Butler-Volmer term ``g_i`` only where the network has the overpotential input
(:data:`~nrmm.battery.models.features.OVERPOTENTIAL_COLUMN`). The low passes are
the exact zero-order-hold discretisation of a first-order lag and the coulomb count the exact
integral of a held current, so the model holds at any sampling interval ``t_s``, not only at
the one it was identified at: the pack steps it at the plant's 0.01 s. Within a step the voltage
is affine in the step's current at frozen validities, plus the asinh term where there is one,
which the pack uses to solve for the current of a requested power.

:class:`StreamingCell` holds the network's local models as physical coefficients (volts, V per
unit SoC, ohms) and evaluates the validities of one operating point; :class:`CellDynamics` is
the state one cell carries between steps (SoC, temperature, low-passed currents, hysteresis
state). The open-circuit voltage ``V_0`` is the zero-current steady state (all low passes at
zero), the mean of both hysteresis branches where the network has them, as
:func:`nrmm.battery.models.interpret.steady_state` defines it.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from nrmm.battery.models.features import (
    HYST_COLUMN,
    LOWPASS_PREFIX,
    OVERPOTENTIAL_COLUMN,
    SOC_COLUMN,
)
from nrmm.battery.models.lmn import OUTPUT_COLUMN
from nrmm.battery.models.validity import centers_and_sigmas

__all__ = ["CellDynamics", "StreamingCell", "blend_into"]

CURRENT, TEMPERATURE = "current_A", "temperature_degC"
_PARTITIONS = (SOC_COLUMN, TEMPERATURE, HYST_COLUMN)


class CellDynamics(NamedTuple):
    """What one cell carries from step to step."""

    soc: float
    temperature_degC: float
    lowpass_A: tuple[float, ...]  # the low-passed currents I_τ, in the order of time_constants_s
    hysteresis: float  # +1 after charge, -1 after discharge (held at |I| <= zero_current_A)


class StreamingCell:
    """The physical local models of a feedback-free LMN cell model (see the module notes).

    Parameters
    ----------
    model
        A fitted :class:`~nrmm.battery.models.cell.LmnCellModel` with ``output_order = 0``,
        every input of order 0 and dead time 0, inputs among SoC, current, low-passed currents
        and the overpotential current, partitions among SoC, temperature and the hysteresis
        state (the sign hysteresis: not one driven by the charge).
    """

    def __init__(self, model: Any) -> None:
        net = model.network_
        if net.output_order != 0:
            raise ValueError(
                f"cell model: the plant pack needs a network without output feedback "
                f"(output_order 0), got {net.output_order} (structure "
                f"{model.structure_.name!r}; use e.g. 'plantlfp')"
            )
        bad = [t.column for t in net.inputs if t.order != 0 or t.delay != 0]
        if bad:
            raise ValueError(
                f"cell model: the plant pack needs undelayed inputs of order 0, got {bad} "
                "(a dead time ties the network to its sampling interval)"
            )
        unknown = [c for c in net.partition_columns if c not in _PARTITIONS]
        if unknown:
            raise ValueError(f"cell model: cannot step partition column(s) {unknown}")
        if model.structure_.hysteresis_soc_span is not None:
            raise ValueError(
                "cell model: the plant pack steps the sign hysteresis state only, not one driven "
                f"by the charge (structure {model.structure_.name!r}: hysteresis_soc_span)"
            )
        self.capacity_Ah = float(model.capacity_Ah_)
        self.coulombic_efficiency = float(model.coulombic_efficiency_)
        self.zero_current_A = float(model.structure_.zero_current_A)
        self.source = str(model.training_.get("sources", "")) if model.training_ else ""
        lowpass = [t.column for t in net.inputs if t.column.startswith(LOWPASS_PREFIX)]
        self.time_constants_s = tuple(float(c[len(LOWPASS_PREFIX) : -1]) for c in lowpass)
        self.coefficients = _physical_coefficients(net, lowpass)
        scale = model.structure_.overpotential_scale_A
        self.overpotential_scale_A = 1.0 if scale is None else float(scale)
        self._partition_columns = net.partition_columns
        self._scalers = [net.scalers[c] for c in net.partition_columns]
        centers, sigmas = centers_and_sigmas(net.lower, net.upper, net.k_sigma)
        self._centers = centers
        self._inv_sigmas = 1.0 / sigmas
        self._has_hysteresis = HYST_COLUMN in net.partition_columns
        self._alpha: dict[float, tuple[float, ...]] = {}
        self._dims = np.array([_PARTITIONS.index(c) for c in net.partition_columns], np.int64)
        self._low = np.array([lo for lo, _ in self._scalers])
        self._inv_span = np.array([1.0 / (hi - lo) for lo, hi in self._scalers])
        self._memo: dict[tuple[float, float, float], list[float]] = {}

    @property
    def blend_arrays(self) -> tuple[np.ndarray, ...]:
        """What :func:`blend_into` takes after the operating point (partition dimensions,
        their normalisation, the validities' centres and inverse widths, the coefficients
        ``[c, b_SoC, R_0, R_τ …, g]``)."""
        return (self._dims, self._low, self._inv_span, self._centers, self._inv_sigmas,
                self.coefficients)  # fmt: skip

    @property
    def has_hysteresis(self) -> bool:
        """Whether the network partitions on the hysteresis state."""
        return self._has_hysteresis

    @property
    def n_lowpass(self) -> int:
        """Number of low-passed current inputs."""
        return len(self.time_constants_s)

    def alphas(self, dt_s: float) -> tuple[float, ...]:
        """``α_τ = exp(−t_s/τ)`` of each low pass at ``dt_s`` (cached)."""
        alpha = self._alpha.get(dt_s)
        if alpha is None:
            if not dt_s > 0.0:
                raise ValueError(f"dt_s: expected a positive step, got {dt_s!r}")
            alpha = tuple(math.exp(-dt_s / tau) for tau in self.time_constants_s)
            self._alpha[dt_s] = alpha
        return alpha

    def at_rest(
        self, soc: float, temperature_degC: float, hysteresis: float = -1.0
    ) -> CellDynamics:
        """A cell at rest (every low pass at zero) at a SoC and temperature."""
        return CellDynamics(
            float(soc), float(temperature_degC), (0.0,) * self.n_lowpass, hysteresis
        )

    def blend(self, soc: float, temperature_degC: float, hysteresis: float) -> list[float]:
        """``Σ_i Φ_i(z) [c_i, b_i, R_0,i, R_τ,i …]`` at one operating point (memoised for the
        last few points: a step asks for the same ones several times)."""
        key = (soc, temperature_degC, hysteresis)
        found = self._memo.get(key)
        if found is not None:
            return found
        coef = np.empty(self.coefficients.shape[1])
        blend_into(coef, soc, temperature_degC, hysteresis, *self.blend_arrays)
        out = coef.tolist()
        if len(self._memo) >= 8:
            self._memo.clear()
        self._memo[key] = out
        return out

    def open_circuit_voltage_V(self, soc: float, temperature_degC: float) -> float:
        """``V_0``: the zero-current steady state, the mean of both hysteresis branches."""
        if not self._has_hysteresis:
            coef = self.blend(soc, temperature_degC, -1.0)
            return coef[0] + coef[1] * soc
        up = self.blend(soc, temperature_degC, 1.0)
        down = self.blend(soc, temperature_degC, -1.0)
        return 0.5 * (up[0] + down[0] + (up[1] + down[1]) * soc)

    def next_hysteresis(self, hysteresis: float, current_A: float) -> float:
        """The hysteresis state after a step at ``current_A``."""
        if abs(current_A) > self.zero_current_A:
            return 1.0 if current_A > 0.0 else -1.0
        return hysteresis

    def soc_increment(self, current_A: float, dt_s: float, capacity_Ah: float) -> float:
        """Coulomb counting over one step (eq. 2.33 with η of eq. 4.19)."""
        eta = self.coulombic_efficiency if current_A > 0.0 else 1.0
        return eta * current_A * dt_s / (3600.0 * capacity_Ah)

    def overpotential_V(
        self, coef: list[float], current_A: float, lowpass_A: tuple[float, ...] | list[float]
    ) -> float:
        """``R_0 I + Σ R_τ I_τ + g I_0 asinh(I/I_0)`` of blended coefficients ``coef``."""
        n = self.n_lowpass
        over = coef[2] * current_A
        for r_tau, x in zip(coef[3 : 3 + n], lowpass_A, strict=True):
            over += r_tau * x
        if coef[3 + n] != 0.0:
            scale = self.overpotential_scale_A
            over += coef[3 + n] * scale * math.asinh(current_A / scale)
        return over

    def affine_voltage(
        self,
        cell: CellDynamics,
        dt_s: float,
        capacity_Ah: float,
        resistance_factor: float,
        charging: bool,
    ) -> tuple[float, float, float]:
        """``(a, r, g)`` with ``V ≈ a + r I + g I_0 asinh(I/I_0)`` over the next step,
        validities frozen at the present SoC and temperature and the branch the current's sign
        will select (``g = 0`` without the overpotential input)."""
        branch = (1.0 if charging else -1.0) if self._has_hysteresis else cell.hysteresis
        coef = self.blend(cell.soc, cell.temperature_degC, branch)
        alpha, n = self.alphas(dt_s), self.n_lowpass
        held, fresh = 0.0, coef[2]
        for r_tau, a_tau, x in zip(coef[3 : 3 + n], alpha, cell.lowpass_A, strict=True):
            held += r_tau * a_tau * x
            fresh += r_tau * (1.0 - a_tau)
        eta = self.coulombic_efficiency if charging else 1.0
        a = coef[0] + coef[1] * cell.soc + resistance_factor * held
        r = coef[1] * eta * dt_s / (3600.0 * capacity_Ah) + resistance_factor * fresh
        return a, r, resistance_factor * coef[3 + n]

    def advance(
        self,
        cell: CellDynamics,
        current_A: float,
        dt_s: float,
        capacity_Ah: float,
        resistance_factor: float,
    ) -> tuple[CellDynamics, float]:
        """The cell after one step at ``current_A`` (temperature unchanged: the pack's thermal
        model moves it) and the step's terminal voltage, the network's own output."""
        lowpass = tuple(
            a * x + (1.0 - a) * current_A
            for a, x in zip(self.alphas(dt_s), cell.lowpass_A, strict=True)
        )
        soc = cell.soc + self.soc_increment(current_A, dt_s, capacity_Ah)
        hyst = self.next_hysteresis(cell.hysteresis, current_A)
        coef = self.blend(soc, cell.temperature_degC, hyst)
        over = self.overpotential_V(coef, current_A, lowpass)
        voltage = coef[0] + coef[1] * soc + resistance_factor * over
        return CellDynamics(soc, cell.temperature_degC, lowpass, hyst), voltage


@njit(cache=True, nogil=True)
def blend_into(
    out: np.ndarray,
    soc: float,
    temperature: float,
    hysteresis: float,
    dims: np.ndarray,
    low: np.ndarray,
    inv_span: np.ndarray,
    centers: np.ndarray,
    inv_sigmas: np.ndarray,
    coefficients: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """Validity-weighted local coefficients at one point (eq. 2.4-2.6) into ``out``: ``dims``
    picks SoC (0), temperature (1) or hysteresis (2) per partition dimension, normalised by
    ``low`` and ``inv_span``; shifted by the largest log-membership so the validities stay exact
    where every membership underflows."""
    n_models, n_dims = centers.shape
    z = np.empty(n_dims)
    for d in range(n_dims):
        raw = soc if dims[d] == 0 else (temperature if dims[d] == 1 else hysteresis)
        z[d] = (raw - low[d]) * inv_span[d]
    log_mu = np.empty(n_models)
    top = -np.inf
    for i in range(n_models):
        acc = 0.0
        for d in range(n_dims):
            u = (z[d] - centers[i, d]) * inv_sigmas[i, d]
            acc -= 0.5 * u * u
        log_mu[i] = acc
        top = max(top, acc)
    out[:] = 0.0
    total = 0.0
    for i in range(n_models):
        mu = math.exp(log_mu[i] - top)
        total += mu
        for j in range(coefficients.shape[1]):
            out[j] += mu * coefficients[i, j]
    for j in range(coefficients.shape[1]):
        out[j] /= total


def _physical_coefficients(net: Any, lowpass: list[str]) -> np.ndarray:
    """Per local model ``[c, b_SoC, R_0, R_τ …, g]`` in V, V, Ω, Ω, Ω from the normalised
    ``ϑ`` (``g`` multiplies ``I_0 asinh(I/I_0)``; zero without the overpotential input)."""
    slices = net.parameter_slices()
    v_low, v_high = net.scalers[OUTPUT_COLUMN]
    span = v_high - v_low
    theta = net.theta
    out = np.zeros((theta.shape[0], 4 + len(lowpass)))
    offset = theta[:, slices["bias"]].sum(axis=1)
    columns = {SOC_COLUMN: 1, CURRENT: 2, **{c: 3 + n for n, c in enumerate(lowpass)}}
    columns[OVERPOTENTIAL_COLUMN] = 3 + len(lowpass)
    for term in net.inputs:
        if term.column not in columns:
            raise ValueError(f"cell model: cannot step input column {term.column!r}")
        low, high = net.scalers[term.column]
        gain = theta[:, slices[term.column]].sum(axis=1) / (high - low)
        out[:, columns[term.column]] = gain * span
        offset = offset - gain * low
    out[:, 0] = v_low + span * offset
    if not math.isfinite(float(np.abs(out).max())):
        raise ValueError("cell model: non-finite local model parameters")
    return out
