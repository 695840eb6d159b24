"""LMN structures of battery cell models: Γ1..Γ5 of Tables 3.1 and 3.2, presets, custom ones.

A structure fixes the input space Q (columns with order and dead time), the partition space Z
(columns with sharpness ``k_σ``, prepartition and whether LOLIMOT may split there), the output
order ``n`` and the number of local models ``M``. The columns are those of a measurement table
plus the features of :mod:`nrmm.battery.models.features`: ``soc_counted``, ``current_A``,
``relax_A``, ``hyst``, ``temperature_degC``.

=========  ============================  ===================================  =================
model      Z (k_σ)                       Q (order)                            prepartition
=========  ============================  ===================================  =================
Γ1, Γ2     SoC 0.75, hyst 0.05           current 5                            hyst 2
Γ3         SoC 0.6, current 0.05,        SoC 0, current 5                     current ± × T 3
           temperature 0.6
Γ4         SoC 0.6, hyst 0.05, T 0.6     SoC 0, current 5                     hyst 2 × T 3
Γ5         SoC 0.6, hyst 0.05, T 0.6     SoC 0, current 5, relax 2            hyst 2 × T 3
=========  ============================  ===================================  =================

Everywhere ``n_voltage = 5`` and ``M = 30``; splits only along SoC (section 2.2.3: the
hysteresis and temperature dimensions are prepartitioned and forbidden). Γ1 and Γ2 share one
structure (they differ by their training data, section 3.4.1).

**A full-rank regressor.** Tables 3.1/3.2 give the SoC order 1 and the relaxation input order 3.
Both make the regressor (nearly) rank-deficient: SoC is the running sum of the current, so two
SoC lags differ by a multiple of ``i(k)`` (exactly but for the coulombic efficiency on charge);
the relaxation input is a third-order filter of ``Δi``, so of its lags ``r(k-d) … r(k-d-3)`` the
newest is a combination of the three older ones and the current lags. Here SoC enters as one
term ``b_SoC · SoC(k)`` (eq. 2.35-2.37 use a single ``b_SoC``) and the relaxation input with
order 2 (three lags, the filter's own order): the regressor has full rank (checked at fit
time, :mod:`nrmm.battery.models.regressor_rank`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field
from typing import Any

from nrmm.battery.models.features import (
    HYST_COLUMN,
    KNEE_COLUMN,
    KNEE_SUFFIX,
    LOWPASS_PREFIX,
    OCV_COLUMN,
    OVERPOTENTIAL_COLUMN,
    RELAX_COLUMN,
    SOC_COLUMN,
    knee_column,
    lowpass_column,
)
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.ocv_curve import PANASONIC_OCV_CURVE_FILE, read_ocv_curve

__all__ = [
    "GAMMA1",
    "GAMMA2",
    "GAMMA3",
    "GAMMA4",
    "GAMMA5",
    "GAMMA5_BV",
    "GAMMA5_LOWPASS",
    "PANASONIC_18650PF",
    "PANASONIC_18650PF_SOC",
    "PLANT_LFP",
    "STRUCTURES",
    "LmnStructure",
    "PartitionTerm",
    "get_structure",
]

CURRENT, TEMPERATURE = "current_A", "temperature_degC"


@dataclass(frozen=True)
class PartitionTerm:
    """One dimension of the partition space Z.

    Parameters
    ----------
    column
        Table column.
    k_sigma
        Sharpness factor of eq. 2.6.
    cuts
        Prepartition cuts in physical units (e.g. ``(0.0,)``: charge / discharge).
    n_initial
        Prepartition into this many equal parts of the training range (when ``cuts`` is empty).
    splittable
        Whether LOLIMOT may split this dimension.
    """

    column: str
    k_sigma: float
    cuts: tuple[float, ...] = ()
    n_initial: int = 1
    splittable: bool = True

    def __post_init__(self) -> None:
        if not self.k_sigma > 0.0:
            raise ValueError(f"PartitionTerm.k_sigma: expected > 0, got {self.k_sigma!r}")
        if int(self.n_initial) != self.n_initial or self.n_initial < 1:
            raise ValueError(
                f"PartitionTerm.n_initial: expected an integer >= 1, got {self.n_initial!r}"
            )
        object.__setattr__(self, "cuts", tuple(float(c) for c in self.cuts))


@dataclass(frozen=True)
class LmnStructure:
    """Input space, partition space and configuration of an LMN cell model.

    ``zero_current_A`` is the threshold below which the hysteresis state holds its value;
    ``lowpass_time_constants_s`` the time constants of the low-passed current features
    (columns :func:`~nrmm.battery.models.features.lowpass_column`) that Q or Z may use.
    ``output_order = 0`` makes a network without output feedback: stable by construction, and
    its equation error is its free-run error. ``knee_soc`` (``s_0``) provides the knee terms
    of :func:`~nrmm.battery.models.features.knee_factor` (``soc_knee`` and the columns
    :func:`~nrmm.battery.models.features.knee_column` of the current and the low passes).
    ``ocv_curve`` (SoC points, volts) provides the column
    :data:`~nrmm.battery.models.features.OCV_COLUMN`, the curve at the counted SoC.
    ``overpotential_scale_A`` (``I0``) provides the column
    :data:`~nrmm.battery.models.features.OVERPOTENTIAL_COLUMN`, ``I0 · asinh(I / I0)``.
    ``hysteresis_soc_span`` (a fraction of the capacity) makes the hysteresis column the
    throughput-driven state of :func:`~nrmm.battery.models.features.hysteresis_state` (None:
    the held sign of the current, as section 2.2.3).
    ``monotone_soc`` keeps every local model's SoC coefficient ``≥ 0`` in the fit (an OCV rises
    with the SoC; :mod:`~nrmm.battery.models.monotone`): for the SoC in Q as one term and no
    output feedback.
    """

    name: str
    inputs: tuple[InputTerm, ...]
    partitions: tuple[PartitionTerm, ...]
    output_order: int = 5
    n_local_models: int = 30
    zero_current_A: float = 0.1
    description: str = ""
    notes: tuple[str, ...] = field(default=())
    lowpass_time_constants_s: tuple[float, ...] = ()
    knee_soc: float | None = None
    ocv_curve: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    overpotential_scale_A: float | None = None
    monotone_soc: bool = False
    hysteresis_soc_span: float | None = None

    def __post_init__(self) -> None:
        if not self.inputs:
            raise ValueError(f"{self.name}: expected at least one input in Q")
        if not self.partitions:
            raise ValueError(f"{self.name}: expected at least one dimension in Z")
        columns = [p.column for p in self.partitions]
        if len(set(columns)) != len(columns):
            raise ValueError(f"{self.name}: partition columns repeat: {columns}")
        if "voltage_V" in columns:
            raise ValueError(f"{self.name}: the output voltage_V cannot be a partition variable")
        if self.output_order < 0 or self.n_local_models < 1:
            raise ValueError(f"{self.name}: expected output_order >= 0 and n_local_models >= 1")
        taus = tuple(float(t) for t in self.lowpass_time_constants_s)
        if any(not t > 0.0 for t in taus) or len(set(taus)) != len(taus):
            raise ValueError(
                f"{self.name}: lowpass_time_constants_s: expected distinct positive time "
                f"constants, got {list(taus)}"
            )
        object.__setattr__(self, "lowpass_time_constants_s", taus)
        used = {t.column for t in self.inputs} | set(columns)
        self._check_knee(used)
        self._check_ocv_curve(used)
        self._check_overpotential(used)
        self._check_monotone()
        span = self.hysteresis_soc_span
        if span is not None:
            if isinstance(span, bool) or not isinstance(span, int | float) or not 0 < span < 1:
                raise ValueError(
                    f"{self.name}: hysteresis_soc_span: expected a fraction of the capacity in "
                    f"(0, 1), got {span!r}"
                )
            object.__setattr__(self, "hysteresis_soc_span", float(span))
        known = {lowpass_column(t) for t in taus}
        bases = {c.removesuffix(KNEE_SUFFIX) for c in used}
        unknown = sorted(c for c in bases if c.startswith(LOWPASS_PREFIX) and c not in known)
        if unknown:
            raise ValueError(
                f"{self.name}: column(s) {unknown} need their time constant in "
                f"lowpass_time_constants_s (has {list(taus)})"
            )

    def _check_knee(self, used: set[str]) -> None:
        if self.knee_soc is not None:
            if not isinstance(self.knee_soc, int | float) or not self.knee_soc > 0.0:
                raise ValueError(f"{self.name}: knee_soc: expected > 0, got {self.knee_soc!r}")
            object.__setattr__(self, "knee_soc", float(self.knee_soc))
            return
        knee = sorted(c for c in used if c == KNEE_COLUMN or c.endswith(KNEE_SUFFIX))
        if knee:
            raise ValueError(f"{self.name}: column(s) {knee} need knee_soc (the knee's s_0)")

    def _check_monotone(self) -> None:
        if not isinstance(self.monotone_soc, bool):
            raise ValueError(f"{self.name}: monotone_soc: expected true or false")
        soc_terms = [t for t in self.inputs if t.column == SOC_COLUMN]
        if self.monotone_soc and (self.output_order != 0 or [t.order for t in soc_terms] != [0]):
            raise ValueError(
                f"{self.name}: monotone_soc needs the SoC in Q as one term of order 0 and no "
                f"output feedback (output_order 0, has {self.output_order})"
            )

    def _check_overpotential(self, used: set[str]) -> None:
        scale = self.overpotential_scale_A
        if scale is None:
            if OVERPOTENTIAL_COLUMN in used:
                raise ValueError(
                    f"{self.name}: column {OVERPOTENTIAL_COLUMN} needs overpotential_scale_A"
                )
            return
        if isinstance(scale, bool) or not isinstance(scale, int | float) or not scale > 0.0:
            raise ValueError(f"{self.name}: overpotential_scale_A: expected > 0, got {scale!r}")
        object.__setattr__(self, "overpotential_scale_A", float(scale))

    def _check_ocv_curve(self, used: set[str]) -> None:
        if self.ocv_curve is None:
            if OCV_COLUMN in used:
                raise ValueError(f"{self.name}: column {OCV_COLUMN} needs ocv_curve")
            return
        try:
            soc, volts = (tuple(float(x) for x in part) for part in self.ocv_curve)
        except (TypeError, ValueError):
            raise ValueError(
                f"{self.name}: ocv_curve: expected (SoC points, volts), got {self.ocv_curve!r}"
            ) from None
        finite = all(math.isfinite(x) for x in (*soc, *volts))
        increasing = all(b > a for a, b in itertools.pairwise(soc))
        if len(soc) < 2 or len(soc) != len(volts) or not finite or not increasing:
            raise ValueError(
                f"{self.name}: ocv_curve: expected two equally long lists of finite numbers, "
                f"at least two points, SoC strictly increasing (got {len(soc)} SoC points, "
                f"{len(volts)} voltages)"
            )
        object.__setattr__(self, "ocv_curve", (soc, volts))

    @property
    def uses_relaxation(self) -> bool:
        """Whether Q or Z holds the relaxation input."""
        return RELAX_COLUMN in {t.column for t in self.inputs} | {p.column for p in self.partitions}

    @property
    def n_initial_partitions(self) -> int:
        """Size of the prepartition grid."""
        out = 1
        for p in self.partitions:
            out *= len(p.cuts) + 1 if p.cuts else p.n_initial
        return out

    def with_changes(self, **changes: Any) -> LmnStructure:
        """A copy with some fields replaced (e.g. ``n_local_models=10``)."""
        values = {f: getattr(self, f) for f in self.__dataclass_fields__}
        values.update(changes)
        return LmnStructure(**values)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        out = asdict(self)
        out["inputs"] = [asdict(t) for t in self.inputs]
        out["partitions"] = [asdict(p) for p in self.partitions]
        out["notes"] = list(self.notes)
        out["lowpass_time_constants_s"] = list(self.lowpass_time_constants_s)
        if self.knee_soc is None:  # the form of the structures before the knee terms
            del out["knee_soc"]
        if self.overpotential_scale_A is None:
            del out["overpotential_scale_A"]
        if not self.monotone_soc:
            del out["monotone_soc"]
        if self.hysteresis_soc_span is None:
            del out["hysteresis_soc_span"]
        if self.ocv_curve is None:
            del out["ocv_curve"]
        else:
            out["ocv_curve"] = [list(part) for part in self.ocv_curve]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LmnStructure:
        """Inverse of :meth:`to_dict` (raises ValueError/TypeError on a malformed dict)."""
        try:
            return cls(
                name=str(data["name"]),
                inputs=tuple(InputTerm(**t) for t in data["inputs"]),
                partitions=tuple(
                    PartitionTerm(**{**p, "cuts": tuple(p.get("cuts", ()))})
                    for p in data["partitions"]
                ),
                output_order=int(data["output_order"]),
                n_local_models=int(data["n_local_models"]),
                zero_current_A=float(data["zero_current_A"]),
                description=str(data.get("description", "")),
                notes=tuple(data.get("notes", ())),
                lowpass_time_constants_s=tuple(data.get("lowpass_time_constants_s", ())),
                knee_soc=data.get("knee_soc"),
                ocv_curve=data.get("ocv_curve"),
                overpotential_scale_A=data.get("overpotential_scale_A"),
                monotone_soc=data.get("monotone_soc", False),
                hysteresis_soc_span=data.get("hysteresis_soc_span"),
            )
        except (KeyError, TypeError) as err:
            raise ValueError(f"structure: malformed description ({err!r})") from None


_SOC_075 = PartitionTerm(SOC_COLUMN, 0.75)
_SOC_06 = PartitionTerm(SOC_COLUMN, 0.6)
_HYST = PartitionTerm(HYST_COLUMN, 0.05, cuts=(0.0,), splittable=False)
_TEMP3 = PartitionTerm(TEMPERATURE, 0.6, n_initial=3, splittable=False)
_CURRENT_SIGN = PartitionTerm(CURRENT, 0.05, cuts=(0.0,), splittable=False)

GAMMA1 = LmnStructure(
    "gamma1",
    inputs=(InputTerm(CURRENT, 5),),
    partitions=(_SOC_075, _HYST),
    description="Table 3.1: Z = [SoC, hyst], Q = [current]; conventional (step) training data",
)
GAMMA2 = GAMMA1.with_changes(
    name="gamma2",
    description="Table 3.1: Z = [SoC, hyst], Q = [current]; optimal-DoE training data",
)
GAMMA3 = LmnStructure(
    "gamma3",
    inputs=(InputTerm(SOC_COLUMN, 0), InputTerm(CURRENT, 5)),
    partitions=(_SOC_06, _CURRENT_SIGN, _TEMP3),
    description="Table 3.2: Z = [SoC, current, T], Q = [SoC, current]",
)
GAMMA4 = LmnStructure(
    "gamma4",
    inputs=(InputTerm(SOC_COLUMN, 0), InputTerm(CURRENT, 5)),
    partitions=(_SOC_06, _HYST, _TEMP3),
    description="Table 3.2: Z = [SoC, hyst, T], Q = [SoC, current]",
)
GAMMA5 = LmnStructure(
    "gamma5",
    inputs=(InputTerm(SOC_COLUMN, 0), InputTerm(CURRENT, 5), InputTerm(RELAX_COLUMN, 2)),
    partitions=(_SOC_06, _HYST, _TEMP3),
    description="Table 3.2: Z = [SoC, hyst, T], Q = [SoC, current, relax]",
)
# Γ5 with the current as a Butler-Volmer overpotential sees it, I0·asinh(I/I0), beside its
# linear current lags (not in Table 3.2). On the virtual LFP cell Γ5's error at the discharge
# peaks of -80..-100 A is about -95 mV, +8 mV at -20..-40 A (`python
# tools/lab_overpotential_trial.py --by-current`): its local models are linear in the current.
# I0 chosen on training data only (fitted on eight of the ten training temperatures of the
# Table 3.3 analog, checked on the other two, `python tools/lab_overpotential_trial.py`):
# 2.5 A beat 1, 5, 8, 15 and 40 A on both (1.87 / 2.19 % against Γ5's 3.32 / 3.03 %).
GAMMA5_BV = GAMMA5.with_changes(
    name="gamma5-bv",
    inputs=(*GAMMA5.inputs, InputTerm(OVERPOTENTIAL_COLUMN, 0)),
    overpotential_scale_A=2.5,
    description="Γ5 + I0·asinh(I/I0) in Q (I0 = 2.5 A, chosen on the virtual LFP cell)",
)

# Γ5's partition space with local equivalent circuits in place of its output feedback and its
# one relaxation input: Q = [SoC, current, the current low-passed at 0.3, 3, 30 and 300 s,
# I0·asinh(I/I0)], no voltage lags. Five voltage lags at 100 Hz explain nearly everything
# (Σa -> 1), which leaves the slow polarisation barely determined, and one relaxation input of a
# single τ cannot hold the cell's spread of time constants. Chosen on training data only (the
# Table 3.3 analog's random excitation, fitted at eight of its ten temperatures, checked at
# 17.5 and 30 °C, the SoC counted at the capacity check's η = 1; `python
# tools/lab_relaxation_trial.py`): held-out NRMSE 0.55 / 0.58 % against gamma5-bv's
# 1.85 / 2.18 %. Not better: low passes at 3/30/300 s (0.59 / 0.62 %), 1/10/100/1000 s
# (0.62 / 0.65 %), 0.1/1/10/100/1000 s (0.59 / 0.67 %); I0 1 A (0.60 / 0.74 %), 5 A
# (0.73 / 0.65 %); gamma5-bv with low passes at 30 and 300 s beside its feedback (0.63 /
# 0.77 %); the relaxation input added (0.55 / 0.57 %: lower, by less than the 0.05 %-points a
# change must gain on both). Without the asinh term it is far worse (3.01 / 2.65 %). Every
# local SoC slope is kept >= 0 (monotone_soc): an OCV rises with the SoC, and the fuzzy
# observer corrects through these slopes; unconstrained, the refinement left 11 of 30 local
# models with a negative one (`python tools/lab_observer_trial.py`), constrained the split
# gives 0.55 / 0.57 % (`python tools/lab_relaxation_trial.py --only gamma5-lowpass-sign`).
# The hysteresis state driven by the charge passed (hysteresis_soc_span), not the sign of the
# last current: in the random excitation the sign flips every second or so, while a cell's OCV
# needs a charge to change branch. On the split, spans of 0.32 / 0.64 / 1.29 / 2.58 / 5.16 % of
# the capacity (50..800 As) gave 0.47 / 0.50, 0.48 / 0.50, 0.48 / 0.54, 0.48 / 0.56 and
# 0.53 / 0.56 % against the sign's 0.55 / 0.57 %: 0.64 % is the lowest mean.
GAMMA5_LOWPASS = GAMMA5_BV.with_changes(
    name="gamma5-lowpass",
    inputs=(
        InputTerm(SOC_COLUMN, 0),
        InputTerm(CURRENT, 0),
        *(InputTerm(lowpass_column(tau), 0) for tau in (0.3, 3.0, 30.0, 300.0)),
        InputTerm(OVERPOTENTIAL_COLUMN, 0),
    ),
    output_order=0,
    lowpass_time_constants_s=(0.3, 3.0, 30.0, 300.0),
    monotone_soc=True,
    hysteresis_soc_span=0.0064,
    description=(
        "Γ5's Z = [SoC, hyst, T]; Q = [SoC, current, current low-passed at 0.3/3/30/300 s, "
        "I0·asinh(I/I0) (I0 = 2.5 A)], no output feedback (local equivalent circuits), every "
        "local SoC slope >= 0, the hysteresis state driven by the charge (span 0.64 % of the "
        "capacity)"
    ),
)

# The Panasonic 18650PF (NCA) drive-cycle data at 0, 10 and 25 degC, 0.1 s. Chosen by the
# held-out error on the training data only: two folds (train three of Cycle_1..4 and the HPPC
# levels of one parity, check the fourth cycle and the other levels); a variant replaces it
# only if it is better on both (docs/cell-models.md, "Modelling the Panasonic data"; the
# pulse-test weights, 4 low passes, a temperature prepartition, M 40, a SoC prepartition, a
# stronger ridge were not):
# * no output feedback (n = 0): at 10 Hz an ARX network's output lags explain nearly everything
#   (Σa -> 1), which leaves the steady state barely determined and the free run fragile; here
#   the dynamics are the current low-passed at 3, 30 and 300 s (an RC ladder spanning the
#   cell's time constants, one coefficient each per local model), so every local model is a
#   local equivalent circuit with its own OCV and resistances, the network is stable by
#   construction and LOLIMOT's least squares already minimise the free-run error;
# * the voltage answers one sample after the logged current: dead time 1 on the current terms;
# * the partition by the cell's own (measured) temperature, splittable, instead of cuts at the
#   chamber temperatures: a 0 degC chamber heats the cell to 1..10 degC, a 25 degC one to 29;
# * sharper validities than Table 3.2's (k_σ = 0.4 instead of 0.6 in both dimensions): the
#   held-out error was lowest at 0.4 of 0.2/0.3/0.4/0.6/0.8 (the OCV's knee at low SoC needs
#   local models that do not blur into their neighbours);
# * no hysteresis partition: below 10 degC the cycles have no regenerative charge, so a charge
#   half would be empty at 0 degC; it gained nothing on the held-out cycles on average.
# The two differ in the SoC's way into Q. PANASONIC_18650PF_SOC has the SoC itself (each local
# model affine in it), the form the fuzzy observer was designed on (it runs the curve too, its
# gains designed on the curve's slope at each local model's SoC centre). PANASONIC_18650PF has
# the measured OCV curve at the SoC instead (the mean of the C/20 test's branches, shipped as
# package data) and Shepherd's knee products κ·i, κ·i_30s (s_0 0.1): a local model's SoC
# response takes the curve's shape and its resistance rises towards empty, where local models
# affine in the SoC extrapolate from the lowest SoC their temperature's data reached. On the
# folds: 0.80 / 1.12 % mean held-out NRMSE against 1.11 / 1.50 % (PANASONIC_18650PF_SOC).
_PANASONIC_DYNAMICS = (
    InputTerm(CURRENT, 0, delay=1),
    *(InputTerm(lowpass_column(tau), 0, delay=1) for tau in (3.0, 30.0, 300.0)),
)


def _panasonic(
    name: str,
    inputs: tuple[InputTerm, ...],
    description: str,
    knee_soc: float | None = None,
    ocv_curve: tuple[tuple[float, ...], tuple[float, ...]] | None = None,
) -> LmnStructure:
    """A Panasonic structure: what both share (Z, no feedback, the low passes) and ``inputs``."""
    return LmnStructure(
        name,
        inputs=inputs,
        partitions=(PartitionTerm(SOC_COLUMN, 0.4), PartitionTerm(TEMPERATURE, 0.4)),
        output_order=0,
        zero_current_A=0.1,
        description=description,
        lowpass_time_constants_s=(3.0, 30.0, 300.0),
        knee_soc=knee_soc,
        ocv_curve=ocv_curve,
    )


PANASONIC_18650PF_SOC = _panasonic(
    "panasonic18650pf-soc",
    (InputTerm(SOC_COLUMN, 0), *_PANASONIC_DYNAMICS),
    "Panasonic 18650PF, SoC in Q (the fuzzy observer's form): Z = [SoC, cell temperature] "
    "(k_σ 0.4), Q = [SoC, current (d=1), current low-passed at 3/30/300 s (d=1)], no output "
    "feedback",
)
PANASONIC_18650PF = _panasonic(
    "panasonic18650pf",
    (
        InputTerm(OCV_COLUMN, 0),
        *_PANASONIC_DYNAMICS,
        InputTerm(knee_column(CURRENT), 0, delay=1),
        InputTerm(knee_column(lowpass_column(30.0)), 0, delay=1),
    ),
    "Panasonic 18650PF preset: Z = [SoC, cell temperature] (k_σ 0.4), Q = [the C/20 OCV "
    "curve at the SoC, current (d=1), current low-passed at 3/30/300 s (d=1), knee products "
    "κ·i, κ·i_30s (d=1, s_0 0.1)], no output feedback",
    knee_soc=0.1,
    ocv_curve=read_ocv_curve(PANASONIC_OCV_CURVE_FILE),
)

# The plant's cell (nrmm.powertrain.lmn_pack): the Panasonic preset's local equivalent circuits
# without its dead time, and gamma5-lowpass's Butler-Volmer term. With no output feedback and
# every current term undelayed, a local model is a continuous-time circuit sampled exactly (the
# low passes are the zero-order-hold discretisation of a first-order lag, the SoC the exact
# integral of a held current), so the network holds at any sampling interval; within a step the
# terminal voltage is affine in that step's current plus g·I0·asinh(I/I0), monotone in it, which
# the pack solves for the current of a requested power (``current_for_power_A``). Chosen on a
# split of the training runs (fit at 15/25/35 °C, check 20/30 °C, free-run NRMSE; `python
# tools/plant_cell_trial.py`): the hysteresis halves (the virtual cell has one-state OCV
# hysteresis) took it from 4.57 % to 2.75 %, and at the capacity check's η = 1 the asinh term
# (I0 = 2.5 A, gamma5-lowpass's) from 2.95 / 2.66 % to 0.99 / 0.62 %. Not taken: M = 30, filters
# at 1/10/100/1000 s, Z without temperature (no better than 2.72 %, before the asinh term); a
# 0.3 s low pass (0.98 / 0.61 %); the hysteresis state driven by the charge (0.70 / 0.62 %: it
# gains on one check only, and the pack steps the sign state). Every local SoC slope >= 0
# (monotone_soc, as gamma5-lowpass: the BMS's observers correct through them) costs nothing on
# the split (0.99 / 0.62 % either way).
PLANT_LFP = LmnStructure(
    "plantlfp",
    inputs=(
        InputTerm(SOC_COLUMN, 0),
        InputTerm(CURRENT, 0),
        *(InputTerm(lowpass_column(tau), 0) for tau in (3.0, 30.0, 300.0)),
        InputTerm(OVERPOTENTIAL_COLUMN, 0),
    ),
    partitions=(
        PartitionTerm(SOC_COLUMN, 0.4),
        PartitionTerm(TEMPERATURE, 0.4),
        _HYST,
    ),
    output_order=0,
    n_local_models=20,
    zero_current_A=0.1,
    lowpass_time_constants_s=(3.0, 30.0, 300.0),
    overpotential_scale_A=2.5,
    monotone_soc=True,
    description=(
        "plant cell preset: Z = [SoC, cell temperature (k_σ 0.4), hyst (charge/discharge "
        "halves)], Q = [SoC, current, current low-passed at 3/30/300 s, I0·asinh(I/I0) "
        "(I0 = 2.5 A)], all undelayed, no output feedback, every local SoC slope >= 0"
    ),
)


def _key(name: str) -> str:
    return name.lower().replace("γ", "gamma").replace("-", "").replace("_", "")


STRUCTURES = {
    s.name: s
    for s in (
        GAMMA1, GAMMA2, GAMMA3, GAMMA4, GAMMA5, GAMMA5_BV, GAMMA5_LOWPASS, PANASONIC_18650PF,
        PANASONIC_18650PF_SOC, PLANT_LFP,
    )
}  # fmt: skip


def get_structure(name: str | LmnStructure) -> LmnStructure:
    """A named structure (``gamma1`` .. ``gamma5``, ``gamma5-bv``, ``gamma5-lowpass``,
    ``panasonic18650pf``,
    ``panasonic18650pf-soc``, ``plantlfp``; case, ``-`` and ``_`` aside) or the one given."""
    if isinstance(name, LmnStructure):
        return name
    if not isinstance(name, str):
        raise TypeError(f"structure: expected a name or an LmnStructure, got {type(name).__name__}")
    by_key = {_key(n): s for n, s in STRUCTURES.items()}
    if _key(name) not in by_key:
        raise ValueError(f"structure: expected one of {sorted(STRUCTURES)}, got {name!r}")
    return by_key[_key(name)]
