"""The LMN cell voltage model: measurement tables -> features -> LOLIMOT -> a fitted model.

:class:`LmnCellModel` is the estimator behind ``nrmm battery identify``: it computes the
inputs of section 2.2.3 (:mod:`nrmm.battery.models.features`) from each table, constructs the local
model network with LOLIMOT for a structure (:mod:`nrmm.battery.models.structures`) under the
stability bound (:mod:`nrmm.battery.models.stability`), refines it on the free-run error
(:mod:`nrmm.battery.models.refine`, early-stopped on held-out training records) and then
simulates (free run) or predicts cell voltages for new tables.

Every table must be one contiguous record sampled uniformly at the model's ``dt_s``:
:func:`prepare_records` makes such records from a raw file explicitly (split at gaps longer
than ``max_gap_s``, resample each record to ``dt_s``, carry SoC and hysteresis across the
gaps). Each record states its start SoC (the first value of its ``soc`` column, else
``attrs["soc_start"]``) and may state ``attrs["hysteresis_start"]`` (default -1).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from nrmm.battery.models.features import (
    DEFAULT_COULOMBIC_EFFICIENCY,
    SOC_COLUMN,
    add_features,
    estimate_relaxation_time_constant,
    hysteresis_state,
)
from nrmm.battery.models.lmn import LocalModelNetwork, check_sampling
from nrmm.battery.models.lolimot import Lolimot
from nrmm.battery.models.refine import OutputErrorRefinement
from nrmm.battery.models.stability import default_stability_bound
from nrmm.battery.models.structures import LmnStructure, get_structure

__all__ = [
    "LmnCellModel",
    "prepare_records",
    "record_capacity_Ah",
    "record_coulombic_efficiency",
    "record_soc_start",
]


class LmnCellModel:
    """LMN battery cell voltage model (sections 2.2, 3.4).

    Parameters
    ----------
    structure
        A structure name (``"gamma5"``, ...) or an :class:`LmnStructure`.
    dt_s
        Sampling interval; default: the step of the first training table.
    capacity_Ah
        Capacity for coulomb counting; default: ``attrs["capacity_Ah"]`` of the tables.
    relaxation_time_constant_s
        ``τ`` of the relaxation input; default: estimated from the rests after pulses in the
        training tables (:func:`~nrmm.battery.models.features.estimate_relaxation_time_constant`).
    coulombic_efficiency
        ``η_cha`` of eq. 4.19; default (None): ``attrs["coulombic_efficiency"]`` of the tables
        (the virtual lab states what its capacity check measured, 1 for PyBaMM's cell), else
        eq. 4.19's 0.99 (:func:`record_coulombic_efficiency`); fitted: ``coulombic_efficiency_``.
        Over a three-hour validation signal of the virtual cell 0.99 drifts the counted SoC by
        11 %.
    n_local_models
        Overrides the structure's ``M``.
    regularization, selection
        Passed to :class:`~nrmm.battery.models.lolimot.Lolimot`.
    stability_bound
        ``ρ_max`` of ``Σ_j |a_ij| ≤ ρ_max``; ``"auto"`` (default): the pole of a 100 s lag at
        ``dt_s`` (:func:`~nrmm.battery.models.stability.default_stability_bound`); ``None``: off.
    refine_iterations
        Most Levenberg-Marquardt iterations of the output-error refinement; 0: LOLIMOT only.
    holdout_every
        Without explicit ``check_tables`` in :meth:`fit`, every ``holdout_every``-th training
        record stops the refinement early (and is not refined on); a single record gives up
        its last ``1/holdout_every`` instead.
    hessian_stride
        The refinement's Gauss-Newton matrix from every ``hessian_stride``-th sample
        (:class:`~nrmm.battery.models.refine.OutputErrorRefinement`).
    rest_keep_s
        Rests longer than this in a training table keep their first ``rest_keep_s`` and last
        10 s (:func:`trim_training_rests`): an overnight or hour-long rest then costs fit time
        in proportion to what it adds (the relaxation, then the rested voltage). Default
        900 s: on the Panasonic training split, pulse tests with their 20 min rests cut to
        900 s fit as well as whole (held-out NRMSE 1.11 % vs 1.12 %), cut to 300 s worse
        (1.18 %). ``None``: every rest whole.
    """

    kind = "lmn"

    def __init__(
        self,
        structure: str | LmnStructure = "gamma5",
        dt_s: float | None = None,
        capacity_Ah: float | None = None,
        relaxation_time_constant_s: float | None = None,
        coulombic_efficiency: float | None = None,
        n_local_models: int | None = None,
        regularization: float = 1e-6,
        selection: str = "one-step",
        stability_bound: float | str | None = "auto",
        refine_iterations: int = 20,
        holdout_every: int = 5,
        hessian_stride: int = 4,
        rest_keep_s: float | None = 900.0,
    ) -> None:
        self.structure = structure
        self.dt_s = dt_s
        self.capacity_Ah = capacity_Ah
        self.relaxation_time_constant_s = relaxation_time_constant_s
        self.coulombic_efficiency = coulombic_efficiency
        self.n_local_models = n_local_models
        self.regularization = regularization
        self.selection = selection
        self.stability_bound = stability_bound
        self.refine_iterations = refine_iterations
        self.holdout_every = holdout_every
        self.hessian_stride = hessian_stride
        self.rest_keep_s = rest_keep_s

    def fit(
        self,
        tables: pd.DataFrame | Sequence[pd.DataFrame],
        check_tables: Sequence[pd.DataFrame] | None = None,
        record_weights: Sequence[float] | None = None,
    ) -> LmnCellModel:
        """Identify the model from contiguous, uniformly sampled measurement tables.

        ``check_tables`` (held-out training records) stop the refinement early; default: every
        ``holdout_every``-th of ``tables`` (LOLIMOT still uses them all). ``record_weights``
        (one per table, default all 1) weight each table's squared errors in LOLIMOT and the
        refinement (e.g. drive cycles against pulse tests); a table of weight 0 is left out.
        """
        tables = _as_list(tables)
        n_given = len(tables)
        tables, weights = _weighted_tables(tables, record_weights)
        if self.rest_keep_s is not None:
            tables, weights = _trimmed(tables, weights, self.rest_keep_s)
        structure = get_structure(self.structure)
        if self.n_local_models is not None:
            structure = structure.with_changes(n_local_models=int(self.n_local_models))
        dt_s = float(self.dt_s) if self.dt_s is not None else _median_step(tables[0])
        for n, table in enumerate(tables):
            try:
                check_sampling(table, dt_s)
            except ValueError as err:
                raise ValueError(f"training table {n}: {err}") from None
        capacity = self.capacity_Ah if self.capacity_Ah is not None else record_capacity_Ah(tables)
        eta = self.coulombic_efficiency
        self.coulombic_efficiency_ = float(
            record_coulombic_efficiency(tables) if eta is None else eta
        )
        tau = self.relaxation_time_constant_s
        if structure.uses_relaxation and tau is None:
            tau = _estimate_tau(tables)
        self.structure_ = structure
        self.dt_s_ = dt_s
        self.capacity_Ah_ = float(capacity)
        self.relaxation_time_constant_s_ = None if tau is None else float(tau)
        bound = self._bound(dt_s)
        self.stability_bound_ = bound
        frames = [self.features(t) for t in tables]
        cpu_start = time.process_time()
        lolimot = Lolimot(
            inputs=structure.inputs,
            partition_columns=[p.column for p in structure.partitions],
            k_sigma=[p.k_sigma for p in structure.partitions],
            dt_s=dt_s,
            output_order=structure.output_order,
            n_local_models=structure.n_local_models,
            initial_cuts={p.column: p.cuts for p in structure.partitions if p.cuts},
            initial_partitions={p.column: p.n_initial for p in structure.partitions},
            split_columns=[p.column for p in structure.partitions if p.splittable],
            regularization=self.regularization,
            selection=self.selection,
            stability_bound=bound,
            nonnegative_columns=[SOC_COLUMN] if structure.monotone_soc else [],
        ).fit(frames, record_weights=weights)
        self.network_ = self.lolimot_network_ = lolimot.network_
        self.fit_cpu_s_ = {"lolimot": time.process_time() - cpu_start, "refinement": 0.0}
        self.refinement_: list[dict[str, Any]] = []
        if self.refine_iterations > 0:
            if check_tables is None:
                (fit_frames, fit_w), (check_frames, check_w) = _holdout(
                    frames, weights, self.holdout_every
                )
            else:
                fit_frames, check_frames = frames, [self.features(t) for t in check_tables]
                fit_w, check_w = weights, [1.0] * len(check_frames)
            refinement = OutputErrorRefinement(
                stability_bound=bound,
                max_iterations=self.refine_iterations,
                hessian_stride=self.hessian_stride,
                nonnegative=_soc_position(lolimot.network_) if structure.monotone_soc else (),
            ).fit(lolimot.network_, fit_frames, check_frames, fit_w, check_w)
            self.network_ = refinement.network_
            self.refinement_ = refinement.history_
            self.fit_cpu_s_["refinement"] = (
                time.process_time() - cpu_start - self.fit_cpu_s_["lolimot"]
            )
        self.history_ = lolimot.history_
        self.splits_ = lolimot.splits_
        self.training_ = {
            "n_tables": n_given,
            "n_records": len(tables),
            "rest_keep_s": self.rest_keep_s,
            "n_samples": lolimot.n_samples_,
            "sources": sorted({str(t.attrs.get("source", "<table>")) for t in tables}),
        }
        return self

    def _bound(self, dt_s: float) -> float | None:
        if self.stability_bound is None:
            return None
        if self.stability_bound == "auto":
            return default_stability_bound(dt_s)
        if isinstance(self.stability_bound, str):
            raise ValueError(
                f"stability_bound: expected 'auto', a number or None, got {self.stability_bound!r}"
            )
        return float(self.stability_bound)

    # -- use -------------------------------------------------------------------------------
    def features(self, table: pd.DataFrame) -> pd.DataFrame:
        """The table with the model's feature columns added (``soc_counted, relax_A, hyst``)."""
        if not hasattr(self, "structure_"):
            raise ValueError("LmnCellModel: not fitted yet (call fit or load a model file)")
        check_sampling(table, self.dt_s_)
        return add_features(
            table,
            dt_s=self.dt_s_,
            capacity_Ah=self.capacity_Ah_,
            soc_start=record_soc_start(table),
            relaxation_time_constant_s=self.relaxation_time_constant_s_,
            zero_current_A=self.structure_.zero_current_A,
            hysteresis_start=float(table.attrs.get("hysteresis_start", -1.0)),
            coulombic_efficiency=self.coulombic_efficiency_,
            lowpass_time_constants_s=self.structure_.lowpass_time_constants_s,
            knee_soc=self.structure_.knee_soc,
            ocv_curve=self.structure_.ocv_curve,
            overpotential_scale_A=self.structure_.overpotential_scale_A,
            hysteresis_soc_span=self.structure_.hysteresis_soc_span,
        )

    def simulate(self, table: pd.DataFrame, y_init: np.ndarray | None = None) -> np.ndarray:
        """Free-run cell voltage in V (initial condition: the first measured voltages)."""
        return self.network_.simulate(self.features(table), y_init)

    def predict(self, table: pd.DataFrame, steps_ahead: int = 1) -> np.ndarray:
        """Series-parallel ``steps_ahead`` prediction of the cell voltage in V."""
        return self.network_.predict(self.features(table), steps_ahead=steps_ahead)

    @property
    def warmup_samples(self) -> int:
        """Samples at the start of a record that are initial condition, not simulation."""
        self._check_fitted()
        return self.network_.max_lag

    def _check_fitted(self) -> None:
        if not hasattr(self, "network_"):
            raise ValueError("LmnCellModel: not fitted yet (call fit or load a model file)")

    @classmethod
    def from_parts(
        cls,
        network: LocalModelNetwork,
        structure: LmnStructure,
        capacity_Ah: float,
        relaxation_time_constant_s: float | None,
        coulombic_efficiency: float,
        extra: dict[str, Any] | None = None,
    ) -> LmnCellModel:
        """A fitted model from its parts (used by :mod:`nrmm.battery.models.io`)."""
        model = cls(
            structure=structure,
            dt_s=network.dt_s,
            capacity_Ah=capacity_Ah,
            relaxation_time_constant_s=relaxation_time_constant_s,
            coulombic_efficiency=coulombic_efficiency,
        )
        model.structure_ = structure
        model.dt_s_ = network.dt_s
        model.capacity_Ah_ = float(capacity_Ah)
        model.coulombic_efficiency_ = float(coulombic_efficiency)
        model.relaxation_time_constant_s_ = relaxation_time_constant_s
        model.network_ = network
        extra = extra or {}
        bound = extra.get("stability_bound")
        model.stability_bound = model.stability_bound_ = None if bound is None else float(bound)
        model.refinement_ = list(extra.get("refinement", []))
        model.history_ = list(extra.get("history", []))
        model.splits_ = list(extra.get("splits", []))
        model.training_ = dict(extra.get("training", {}))
        return model


def prepare_records(
    table: pd.DataFrame,
    dt_s: float,
    max_gap_s: float = 120.0,
    min_samples: int = 50,
    zero_current_A: float = 0.1,
    hysteresis_start: float = -1.0,
) -> list[pd.DataFrame]:
    """Contiguous records of a raw table, each uniformly sampled at ``dt_s``: the explicit step.

    The table is split where its time step exceeds ``max_gap_s`` (hidden pauses, long
    unlogged rests: no dynamic state is carried across); each record is resampled to ``dt_s``
    (:func:`nrmm.signals.resample_uniform`) unless it already steps by it. Records shorter than
    ``min_samples`` are dropped. Each record gets ``attrs["hysteresis_start"]`` (the hysteresis
    state just before it: it persists through a rest) and ``attrs["record"]``.
    """
    from nrmm.signals import resample_uniform, split_at_gaps

    if not dt_s > 0.0:
        raise ValueError(f"dt_s: expected a positive interval, got {dt_s}")
    hyst = hysteresis_state(table["current_A"].to_numpy(float), zero_current_A, hysteresis_start)
    records: list[pd.DataFrame] = []
    offset = 0
    for part in split_at_gaps(table, max_gap_s):
        before = hyst[offset - 1] if offset > 0 else hysteresis_start
        offset += len(part)
        try:
            check_sampling(part, dt_s)
            record = part
        except ValueError:
            if part["time_s"].iloc[-1] - part["time_s"].iloc[0] < min_samples * dt_s:
                continue
            record = resample_uniform(part, dt_s)
        if len(record) < min_samples:
            continue
        record.attrs["hysteresis_start"] = float(before)
        record.attrs["record"] = len(records)
        records.append(record)
    if not records:
        raise ValueError(
            f"{table.attrs.get('source', '<table>')}: no contiguous record of at least "
            f"{min_samples} samples at dt_s = {dt_s:g} s"
        )
    return records


def trim_training_rests(
    tables: Sequence[pd.DataFrame], rest_keep_s: float, zero_current_A: float = 0.05
) -> list[pd.DataFrame]:
    """Training records with every rest longer than ``rest_keep_s + 10`` s shortened.

    Each table is cut by :func:`nrmm.signals.trim_rests` (a rest keeps its first
    ``rest_keep_s`` and last 10 s); each piece's ``attrs["hysteresis_start"]`` is the
    hysteresis state at its first sample (it persists through the removed rest).
    """
    from nrmm.signals import trim_rests

    out: list[pd.DataFrame] = []
    for table in tables:
        pieces = trim_rests(table, keep_after_s=rest_keep_s, zero_current_A=zero_current_A)
        if len(pieces) == 1:
            out.append(table)
            continue
        start = float(table.attrs.get("hysteresis_start", -1.0))
        hyst = hysteresis_state(table["current_A"].to_numpy(float), 0.1, start)
        t = table["time_s"].to_numpy(float)
        for piece in pieces:
            first = int(np.searchsorted(t, piece["time_s"].iloc[0]))
            piece.attrs["hysteresis_start"] = float(hyst[first - 1]) if first > 0 else start
            out.append(piece)
    return out


def record_soc_start(table: pd.DataFrame) -> float:
    """The start SoC of a record: its first ``soc`` value, else ``attrs["soc_start"]``."""
    if "soc" in table.columns:
        return float(table["soc"].iloc[0])
    if "soc_start" in table.attrs:
        return float(table.attrs["soc_start"])
    raise ValueError(
        f"{table.attrs.get('source', '<table>')}: the start SoC is unknown: expected a 'soc' "
        "column or attrs['soc_start']"
    )


def record_capacity_Ah(tables: Sequence[pd.DataFrame]) -> float:
    """The capacity the tables state in ``attrs["capacity_Ah"]`` (they must agree)."""
    values = {float(t.attrs["capacity_Ah"]) for t in tables if "capacity_Ah" in t.attrs}
    if not values:
        raise ValueError(
            "capacity_Ah: not given and no table states attrs['capacity_Ah']; pass it explicitly"
        )
    if max(values) - min(values) > 1e-9 * max(values):
        raise ValueError(f"capacity_Ah: the tables state different capacities {sorted(values)}")
    return values.pop()


def _soc_position(network: LocalModelNetwork) -> tuple[int]:
    return (network.parameter_slices()[SOC_COLUMN].start,)


def record_coulombic_efficiency(tables: Sequence[pd.DataFrame]) -> float:
    """The charge efficiency the tables state in ``attrs["coulombic_efficiency"]`` (they must
    agree), else :data:`~nrmm.battery.models.features.DEFAULT_COULOMBIC_EFFICIENCY` (eq. 4.19)."""
    values = {
        float(t.attrs["coulombic_efficiency"]) for t in tables if "coulombic_efficiency" in t.attrs
    }
    if not values:
        return DEFAULT_COULOMBIC_EFFICIENCY
    if max(values) - min(values) > 1e-9:
        raise ValueError(
            f"coulombic_efficiency: the tables state different values {sorted(values)}"
        )
    value = values.pop()
    if not 0.0 < value <= 1.0:
        raise ValueError(f"coulombic_efficiency: expected 0 < η <= 1 in the tables, got {value}")
    return value


def _estimate_tau(tables: list[pd.DataFrame]) -> float:
    taus = []
    for table in tables:
        try:
            taus.append(estimate_relaxation_time_constant(table)["time_constant_s"])
        except ValueError:
            continue
    if not taus:
        raise ValueError(
            "relaxation_time_constant_s: not given, and the training tables hold no rest after a "
            "pulse to estimate it from; pass it explicitly"
        )
    return float(np.median(taus))


def _weighted_tables(
    tables: list[pd.DataFrame], record_weights: Sequence[float] | None
) -> tuple[list[pd.DataFrame], list[float]]:
    """The tables of positive weight and their weights (all 1 without ``record_weights``)."""
    if record_weights is None:
        return tables, [1.0] * len(tables)
    weights = [float(w) for w in record_weights]
    if len(weights) != len(tables):
        raise ValueError(
            f"record_weights: expected one weight per table ({len(tables)}), got {len(weights)}"
        )
    if not all(np.isfinite(w) and w >= 0.0 for w in weights) or max(weights) <= 0.0:
        raise ValueError(f"record_weights: expected finite weights >= 0, not all 0, got {weights}")
    kept = [(t, w) for t, w in zip(tables, weights, strict=True) if w > 0.0]
    return [t for t, _ in kept], [w for _, w in kept]


def _trimmed(
    tables: list[pd.DataFrame], weights: list[float], rest_keep_s: float
) -> tuple[list[pd.DataFrame], list[float]]:
    """:func:`trim_training_rests` table by table, each piece keeping its table's weight."""
    out_tables: list[pd.DataFrame] = []
    out_weights: list[float] = []
    for table, weight in zip(tables, weights, strict=True):
        pieces = trim_training_rests([table], rest_keep_s)
        out_tables += pieces
        out_weights += [weight] * len(pieces)
    return out_tables, out_weights


def _holdout(
    frames: list[pd.DataFrame], weights: list[float], every: int
) -> tuple[tuple[list[pd.DataFrame], list[float]], tuple[list[pd.DataFrame], list[float]]]:
    """Split training records (and their weights) into refined and held-out ones (every
    ``every``-th held out)."""
    if int(every) != every or every < 2:
        raise ValueError(f"holdout_every: expected an integer >= 2, got {every!r}")
    if len(frames) == 1:
        frame = frames[0]
        cut = len(frame) - len(frame) // every
        return ([frame.iloc[:cut]], weights), ([frame.iloc[cut:]], weights)
    held = [n for n in range(len(frames)) if (n + 1) % every == 0] or [len(frames) - 1]
    kept = [n for n in range(len(frames)) if n not in held] or list(range(len(frames)))
    return _pick(frames, weights, kept), _pick(frames, weights, held)


def _pick(
    frames: list[pd.DataFrame], weights: list[float], index: list[int]
) -> tuple[list[pd.DataFrame], list[float]]:
    return [frames[n] for n in index], [weights[n] for n in index]


def _median_step(table: pd.DataFrame) -> float:
    return float(np.median(np.diff(table["time_s"].to_numpy(float))))


def _as_list(tables: pd.DataFrame | Sequence[pd.DataFrame]) -> list[pd.DataFrame]:
    if isinstance(tables, pd.DataFrame):
        return [tables]
    out = list(tables)
    if not out:
        raise ValueError("expected at least one measurement table, got none")
    for n, t in enumerate(out):
        if not isinstance(t, pd.DataFrame):
            raise TypeError(f"table {n}: expected a pandas DataFrame, got {type(t).__name__}")
    return out
