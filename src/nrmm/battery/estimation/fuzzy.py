r"""The fuzzy SoC observer of section 2.6.2 behind the estimator protocol.

The LMN cell model in augmented state space with local Kalman gains
(:mod:`nrmm.battery.estimation.fuzzy_design`), run one sample at a time
(:mod:`nrmm.battery.estimation.fuzzy_kernel`). :meth:`FuzzySocObserver.step` is what a BMS
calls per sample; :meth:`FuzzySocObserver.estimate` runs the same compiled step over a table,
so both agree sample for sample. Every input feature of the network is updated recursively
from the measured current and temperature (the SoC is the observer's own state).

**An OCV curve in Q** in place of the SoC (the ``panasonic18650pf`` preset; networks without
output feedback): the state stays the SoC, the curve is read at the a-priori SoC in the
prediction (exact, so the free run is the network's) and linearised there for the covariance
and the start-up gain; the fixed local gains are designed on the curve's slope at each local
model's SoC centre (:mod:`~nrmm.battery.estimation.fuzzy_design`).

**Knee terms** (``κ(SoC)`` and its products with the current and the low-passed currents,
:func:`~nrmm.battery.models.features.knee_factor`) are computed from the a-priori SoC, as
the validities are, so the uncorrected observer reproduces the network's free run exactly.
The local gains are designed on each local model's affine SoC slope (``C_i``, the knee's
SoC derivative left out of the linearisation): the knee bends the prediction, not the gain.

**Validities.** ``validity_at="prior"`` (default) evaluates ``Φ_i`` at the partition point of
sample k with the a-priori SoC ``ŝ(k-1) + Δ(k)``: known before ``y(k)`` is measured, and exactly
what :meth:`LocalModelNetwork.simulate` does, so without correction the observer reproduces the
free run. ``validity_at="previous"`` is eq. 2.39/2.42 literally: ``Φ_i(k-1)``.

**Robustness.** The internal state may leave [0, 1] (a 200 % start); the SoC handed out is
bounded to [0, 1] and flagged (:data:`FLAG_SOC_OUTSIDE`). A missing or implausible voltage skips
the correction, a missing current counts no charge, a repeated sample (zero time step) is
skipped, a dropped one integrates the charge and the low-passed currents over the longer step
(the network's lags still advance by one sample); each is flagged. The estimate is never NaN: a
step that would produce a non-finite state keeps the prior.

**Uncertainty.** ``soc_sd`` is the square root of the SoC entry of the error covariance of this
fixed-gain filter, propagated with the blended local matrices from ``initial_soc_sd`` at the
reset: meaningful when ``Q`` and ``R`` are (``R`` from the model's voltage error,
:func:`~nrmm.battery.estimation.fuzzy_design.measurement_noise_from_volts`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from nrmm.battery.estimation.base import SocEstimate, SocTrajectory, check_table, time_steps
from nrmm.battery.estimation.fuzzy_design import (
    ObserverDesign,
    ProcessNoise,
    design_observer,
    measurement_noise_from_volts,
)
from nrmm.battery.estimation.fuzzy_kernel import (
    KIND_CURRENT,
    KIND_HYST,
    KIND_HYST_CHARGE,
    KIND_KNEE,
    KIND_KNEE_PRODUCT,
    KIND_LOWPASS,
    KIND_OVERPOTENTIAL,
    KIND_RELAX,
    KIND_TEMPERATURE,
    SCAL_HANDED_OVER,
    observer_run,
    observer_sample,
)
from nrmm.battery.models.features import (
    HYST_COLUMN,
    KNEE_COLUMN,
    KNEE_SUFFIX,
    OCV_COLUMN,
    OVERPOTENTIAL_COLUMN,
    RELAX_COLUMN,
    SOC_COLUMN,
    lowpass_column,
)
from nrmm.battery.models.lmn import OUTPUT_COLUMN

__all__ = [
    "FuzzySocObserver",
    "ObserverDesign",
    "ProcessNoise",
    "design_observer",
    "measurement_noise_from_volts",
]


class FuzzySocObserver:
    """The fuzzy SoC observer on a fitted LMN cell model (the SocEstimator protocol).

    Parameters
    ----------
    model
        A fitted :class:`~nrmm.battery.models.cell.LmnCellModel` with the SoC, or an OCV curve
        at the SoC on a network without output feedback, in its input space.
    process_noise, measurement_noise, validity_at, gain_blending
        See :func:`design_observer` (defaults: section 3.7.1, ``Q = I``, ``R = 25000``).
    voltage_margin
        A voltage further than this fraction of the training range outside it is implausible.
    initial_soc_sd
        Standard deviation of the SoC guess at :meth:`reset` (fraction), the start of ``P``.
    hysteresis_start
        The hysteresis state before the first sample (``estimate`` takes a table's
        ``attrs["hysteresis_start"]`` instead when it states one).
    startup_gain
        Until the propagated SoC variance has fallen to ``handover_ratio`` times the local
        filters' steady state, correct with the gain of the propagated covariance
        (:mod:`~nrmm.battery.estimation.fuzzy_kernel`), then with the blended local gains;
        ``False``: the local steady-state gains from the first sample (the dissertation).
    handover_ratio
        The hand-over margin (≥ 1): the propagated variance approaches the steady state from
        above and reaches it only asymptotically, so ``1`` would never hand over.
    startup_iterations
        Measurement updates per sample during the start-up of a network without output
        feedback (``n = 0``): each relinearises the output at the last estimate (the iterated
        extended Kalman update), so a steep local OCV slope at a wrong guess does not stop the
        first correction short while the covariance collapses; ``1``: the plain update.
    soc_margin
        The corrected SoC state is bounded to [-soc_margin, 1 + soc_margin] (fraction), the
        output states to the plausible voltage range (``voltage_margin``).
    """

    def __init__(
        self,
        model,
        process_noise: float | np.ndarray | ProcessNoise = 1.0,
        measurement_noise: float = 25000.0,
        validity_at: str = "prior",
        voltage_margin: float = 0.25,
        gain_blending: str = "validity",
        initial_soc_sd: float = 0.3,
        hysteresis_start: float = -1.0,
        startup_gain: bool = True,
        handover_ratio: float = 2.0,
        soc_margin: float = 0.02,
        startup_iterations: int = 10,
    ) -> None:
        if not initial_soc_sd > 0.0:
            raise ValueError(f"initial_soc_sd: expected > 0, got {initial_soc_sd}")
        if not handover_ratio >= 1.0:
            raise ValueError(f"handover_ratio: expected >= 1, got {handover_ratio}")
        if not (isinstance(startup_iterations, int) and startup_iterations >= 1):
            raise ValueError(
                f"startup_iterations: expected an integer >= 1, got {startup_iterations}"
            )
        if not soc_margin >= 0.0:
            raise ValueError(f"soc_margin: expected >= 0 (SoC fraction), got {soc_margin}")
        if hysteresis_start not in (-1.0, 1.0):
            raise ValueError(f"hysteresis_start: expected +1 or -1, got {hysteresis_start}")
        self.model = model
        self.design = design_observer(
            model, process_noise, measurement_noise, validity_at, gain_blending
        )
        self.voltage_margin = float(voltage_margin)
        self.initial_soc_sd = float(initial_soc_sd)
        self.hysteresis_start = float(hysteresis_start)
        self.startup_gain = bool(startup_gain)
        self.handover_ratio = float(handover_ratio)
        self.soc_margin = float(soc_margin)
        self.startup_iterations = int(startup_iterations)
        self._signals = _signal_bank(model)
        self._args = self._kernel_arguments()
        self.reset(0.5)

    # -- the SocEstimator protocol ---------------------------------------------------------
    def reset(self, soc0: float, hysteresis_start: float | None = None) -> None:
        """Start again from the SoC guess ``soc0``: features at rest, ``P`` from
        ``initial_soc_sd``."""
        if not math.isfinite(soc0):
            raise ValueError(f"soc0: expected a finite SoC, got {soc0}")
        d, bank = self.design, self._signals
        x = np.zeros(d.n_x)
        x[d.soc_index :] = float(soc0)
        p_diag = np.full(d.n_x, d.R)
        p_diag[d.soc_index :] = self.initial_soc_sd**2
        hist = np.zeros((len(bank.names), self.model.network_.max_lag + 1))
        filt = np.zeros((len(bank.names), 4))
        hyst = self.hysteresis_start if hysteresis_start is None else float(hysteresis_start)
        for s, kind in enumerate(bank.kind):
            if kind in (KIND_HYST, KIND_HYST_CHARGE):
                filt[s, 0] = hyst
            elif kind == KIND_TEMPERATURE:
                filt[s, 0] = bank.low[s] + 0.5 * bank.span[s]  # until one is measured
        scal = np.array([0.0, float(np.mean(self._v_range)), self.initial_soc_sd, 0.0])
        self._state = (x, np.diag(p_diag), hist, filt, scal)

    def step(
        self, current_A: float, voltage_V: float, temperature_degC: float, dt_s: float
    ) -> SocEstimate:
        """Take one measured sample, ``dt_s`` after the previous one (0 on the first)."""
        soc, sd, v_hat, flags = observer_sample(  # type: ignore[call-arg]
            *self._state, *self._args, float(current_A), float(voltage_V),
            float(temperature_degC), float(dt_s), True,
        )  # fmt: skip
        return SocEstimate(min(max(soc, 0.0), 1.0), sd, soc, v_hat, flags)

    def estimate(self, table: pd.DataFrame, soc_init: float, correct: bool = True) -> SocTrajectory:
        """The estimate for every row of a measurement table, from ``soc_init``: the compiled
        :meth:`step` over the rows. ``correct=False`` runs the augmented model without
        correction (the free run)."""
        if not isinstance(table, pd.DataFrame):
            raise TypeError(f"expected a pandas DataFrame, got {type(table).__name__}")
        needs_temperature = KIND_TEMPERATURE in self._signals.kind
        columns = ("time_s", "current_A", OUTPUT_COLUMN)
        check_table(table, columns + (("temperature_degC",) if needs_temperature else ()))
        if not np.isfinite(soc_init):
            raise ValueError(f"soc_init: expected a finite SoC, got {soc_init}")
        t = table["time_s"].to_numpy(float)
        dt = time_steps(t)
        temperature = (
            table["temperature_degC"].to_numpy(float)
            if "temperature_degC" in table.columns
            else np.full(t.size, np.nan)
        )
        if needs_temperature and not np.isfinite(temperature).any():
            raise ValueError("temperature_degC: expected at least one finite temperature")
        self.reset(
            float(soc_init), float(table.attrs.get("hysteresis_start", self.hysteresis_start))
        )
        if needs_temperature:  # the first finite temperature until one is measured
            first = temperature[np.isfinite(temperature)][0]
            self._state[3][self._signals.kind == KIND_TEMPERATURE, 0] = first
        out = np.empty((t.size, 3))
        flags = np.empty(t.size, dtype=np.int64)
        observer_run(  # type: ignore[call-arg]
            *self._state, *self._args, table["current_A"].to_numpy(float),
            table[OUTPUT_COLUMN].to_numpy(float), temperature, dt, bool(correct), out, flags,
        )  # fmt: skip
        return SocTrajectory(
            time_s=t,
            soc=np.clip(out[:, 0], 0.0, 1.0),
            soc_internal=out[:, 0],
            voltage_hat_V=out[:, 2],
            flags=flags,
            soc_sd=out[:, 1],
        )

    @property
    def handed_over(self) -> bool:
        """Whether the start-up gain has handed over to the blended local gains since the
        last :meth:`reset` (always ``True`` without ``startup_gain``)."""
        return not self.startup_gain or bool(self._state[4][SCAL_HANDED_OVER])

    # -- helpers ---------------------------------------------------------------------------
    @property
    def _v_range(self) -> tuple[float, float]:
        return self.model.network_.scalers[OUTPUT_COLUMN]

    def _kernel_arguments(self) -> tuple:
        d, net, bank = self.design, self.model.network_, self._signals
        low, high = self._v_range
        margin = self.voltage_margin * (high - low)
        cfg = np.array([
            3600.0 * self.model.capacity_Ah_, float(self.model.coulombic_efficiency_), net.dt_s,
            low, high - low, low - margin, high + margin, d.soc_low, d.soc_span, d.R,
            self.soc_margin, self.handover_ratio, -self.voltage_margin, 1.0 + self.voltage_margin,
            float(self.model.structure_.knee_soc or 0.0),
        ])  # fmt: skip
        previous = int(d.validity_at == "previous")
        startup = int(self.startup_gain)
        icfg = np.array(
            [
                d.n_output, d.soc_index, net.max_lag, previous, startup, self.startup_iterations,
                int(d.ocv_in_q),
            ],
            np.int64,
        )  # fmt: skip
        return tuple(
            np.ascontiguousarray(a)
            for a in (
                d.a_row, d.b_row, d.K, d.C_linear, d.ocv_coef, d.ocv_soc, d.ocv_norm, d.Q,
                d.P[:, d.soc_index, d.soc_index], d.shared_A, d.centers, d.inv_sigma2,
                bank.part_sig, bank.kind, bank.param, bank.low, bank.span,
                bank.reg_sig, bank.reg_lag, cfg, icfg,
            )
        )  # fmt: skip


@dataclass(frozen=True)
class SignalBank:
    """The recursively computed input features of the network: which (``kind``, ``param``: the
    time constant or threshold), their normalisation, where each regressor and partition
    variable reads them (``part_sig = -1``: the observer's SoC)."""

    names: tuple[str, ...]
    kind: np.ndarray
    param: np.ndarray
    low: np.ndarray
    span: np.ndarray
    reg_sig: np.ndarray
    reg_lag: np.ndarray
    part_sig: np.ndarray


def _signal_kind(model, name: str, names: tuple[str, ...]) -> tuple[int, float]:
    structure = model.structure_
    lowpass = {lowpass_column(t): t for t in structure.lowpass_time_constants_s}
    if name == "current_A":
        return KIND_CURRENT, 0.0
    if name in lowpass:
        return KIND_LOWPASS, float(lowpass[name])
    if name == RELAX_COLUMN:
        if model.relaxation_time_constant_s_ is None:
            raise ValueError(f"{RELAX_COLUMN}: the model has no relaxation time constant")
        return KIND_RELAX, float(model.relaxation_time_constant_s_)
    if name == HYST_COLUMN and structure.hysteresis_soc_span is not None:
        return KIND_HYST_CHARGE, structure.hysteresis_soc_span * 3600.0 * model.capacity_Ah_
    if name == HYST_COLUMN:
        return KIND_HYST, float(structure.zero_current_A)
    if name == "temperature_degC":
        return KIND_TEMPERATURE, 0.0
    if name == KNEE_COLUMN:
        return KIND_KNEE, 0.0
    if name == OVERPOTENTIAL_COLUMN and structure.overpotential_scale_A is not None:
        return KIND_OVERPOTENTIAL, float(structure.overpotential_scale_A)
    if name.endswith(KNEE_SUFFIX):
        return KIND_KNEE_PRODUCT, float(names.index(_knee_base(name)))
    raise ValueError(
        f"the fuzzy observer cannot compute the network input {name!r} per sample; "
        "expected current_A, temperature_degC, relax_A, hyst, current_lp_*, "
        f"{OVERPOTENTIAL_COLUMN} or the knee terms"
    )


def _knee_base(name: str) -> str:
    """The signal a knee product multiplies (``current_A_knee`` → ``current_A``)."""
    return name[: -len(KNEE_SUFFIX)]


def _signal_names(net) -> tuple[str, ...]:
    """The signals the network reads but the SoC and the OCV curve (the kernel's state), each
    knee product after the signal it multiplies (which is computed even where the network does
    not read it by itself)."""
    names: list[str] = []
    for column in [t.column for t in net.inputs] + list(net.partition_columns):
        if column in (SOC_COLUMN, OCV_COLUMN) or column in names:
            continue
        if column != KNEE_COLUMN and column.endswith(KNEE_SUFFIX):
            base = _knee_base(column)
            if base not in names:
                names.append(base)
        names.append(column)
    return tuple(names)


def _signal_bank(model) -> SignalBank:
    net = model.network_
    names = _signal_names(net)
    kinds = [_signal_kind(model, name, names) for name in names]
    scale = {c: net.scalers.get(c, (0.0, 1.0)) for c in names}  # a base alone: raw units
    reg_sig, reg_lag = [], []
    for term in net.inputs:
        if term.column in (SOC_COLUMN, OCV_COLUMN):  # the observer's state, in the kernel
            continue
        for j in range(term.delay, term.delay + term.order + 1):
            reg_sig.append(names.index(term.column))
            reg_lag.append(j)
    part_sig = [-1 if c == SOC_COLUMN else names.index(c) for c in net.partition_columns]
    return SignalBank(
        names=names,
        kind=np.array([k for k, _ in kinds], np.int64),
        param=np.array([p for _, p in kinds], float),
        low=np.array([scale[c][0] for c in names]),
        span=np.array([scale[c][1] - scale[c][0] for c in names]),
        reg_sig=np.array(reg_sig, np.int64),
        reg_lag=np.array(reg_lag, np.int64),
        part_sig=np.array(part_sig, np.int64),
    )
