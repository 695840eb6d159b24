r"""The equal-budget random control of an optimal excitation.

Whether the D-optimal sequences (section 2.3) earn their place is a question of the optimisation
alone only when everything else is equal: the same pulses, rests and SoC levels, the same
duration, and in every sample the same current bounds (the load cycle's histogram intervals
and the limitation ratio). :func:`random_control` keeps all of that from an
:class:`~nrmm.battery.doe.constraints.ExcitationDesign` and replaces each optimised sequence by a
random current: per hold of ``hold_s`` a fraction ``r`` drawn uniformly from [0, 1], the current
``lower + r (upper - lower)`` of the sample-wise bounds (so it stays within them while they move
with the SoC), then projected to a zero net charge within the same bounds
(:func:`~nrmm.battery.doe.optimizer.project_charge_neutral`), so that every sequence ends at its
level and the pulses that follow reach theirs as in the design.

Only a charge-neutral design (``charge_neutral=True``, ``nrmm battery doe --charge-neutral``)
has a control: otherwise the design's pulses compensate drifts the control does not have.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from nrmm.battery.doe.constraints import ExcitationDesign
from nrmm.battery.doe.optimizer import project_charge_neutral

__all__ = ["random_control"]

CHARGE_TOLERANCE_AS = 1e-6  # net charge of a sequence that counts as zero (A·s)


def random_control(
    design: ExcitationDesign, seed: int = 0, hold_s: float = 2.0
) -> ExcitationDesign:
    """``design`` with every optimised sequence replaced by a random current (module docstring).

    ``hold_s`` is the time a drawn fraction is held (default 2 s, the design's default
    ``max_piece_s``: the bounds' own pieces). The pulses, rests, bounds and segments are those of
    ``design``; ``levels`` (the design's log-dets) is empty.
    """
    if not hold_s >= design.dt_s:
        raise ValueError(f"hold_s: expected >= the sampling interval {design.dt_s} s, got {hold_s}")
    rng = np.random.default_rng(seed)
    hold = max(1, round(hold_s / design.dt_s))
    current = design.current_A.copy()
    seg = design.segments
    rows = zip(seg["kind"], seg["level"], seg["start"], seg["n_samples"], strict=True)
    for kind, level, start, n in rows:
        if kind != "optimal":
            continue
        span = slice(int(start), int(start) + int(n))
        net_As = float(design.current_A[span].sum() * design.dt_s)
        if abs(net_As) > CHARGE_TOLERANCE_AS:
            raise ValueError(
                f"design: the sequence at SoC level {float(level):.3f} has a net charge of "
                f"{net_As:.3g} A·s; a random control needs a charge-neutral design "
                "(charge_neutral=True, nrmm battery doe --charge-neutral)"
            )
        current[span] = _random_sequence(design.lower_A[span], design.upper_A[span], hold, rng)
    return replace(design, current_A=current, levels=[])


def _random_sequence(
    lower: np.ndarray, upper: np.ndarray, hold: int, rng: np.random.Generator
) -> np.ndarray:
    """A current within ``[lower, upper]``, a uniform fraction of the range per ``hold``
    samples, projected to a zero sum within the same bounds."""
    fraction = np.repeat(rng.uniform(size=-(-lower.size // hold)), hold)[: lower.size]
    return project_charge_neutral(lower + fraction * (upper - lower), lower, upper)
