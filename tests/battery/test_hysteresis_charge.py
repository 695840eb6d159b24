"""The hysteresis state driven by the charge (``LmnStructure.hysteresis_soc_span``).

References: the closed form of the recursion under a constant current, the sign state it
replaces, and the structures' checks.
"""

from __future__ import annotations

import numpy as np
import pytest

from nrmm.battery.models.features import hysteresis_state
from nrmm.battery.models.structures import GAMMA5, GAMMA5_LOWPASS, LmnStructure

DT, SPAN = 0.01, 50.0


def test_a_constant_current_moves_the_state_geometrically_with_the_charge():
    i = np.full(2000, 20.0)  # 0.2 As a step, 0.4 % of the span
    h = hysteresis_state(i, 0.1, -1.0, DT, SPAN)
    k = np.arange(1, i.size + 1)
    np.testing.assert_allclose(h, 1.0 - 2.0 * (1.0 - 20.0 * DT / SPAN) ** k, rtol=0, atol=1e-12)
    back = hysteresis_state(-i, 0.1, 1.0, DT, SPAN)
    np.testing.assert_allclose(back, -h, atol=1e-12)  # odd in the current


def test_rest_holds_the_state_and_a_step_beyond_the_span_saturates():
    i = np.r_[np.full(100, 10.0), np.zeros(500)]
    h = hysteresis_state(i, 0.1, -1.0, DT, SPAN)
    assert np.all(h[100:] == h[99]) and -1.0 < h[99] < 1.0
    big = hysteresis_state(np.array([-1e5, 1e5]), 0.1, 1.0, DT, SPAN)
    np.testing.assert_array_equal(big, [-1.0, 1.0])
    np.testing.assert_array_equal(  # without a span: the held sign of section 2.2.3
        hysteresis_state(i, 0.1, -1.0), np.r_[np.ones(600)]
    )


def test_bad_spans_are_refused():
    with pytest.raises(ValueError, match="charge_span_As, dt_s"):
        hysteresis_state(np.ones(3), 0.1, -1.0, None, SPAN)
    with pytest.raises(ValueError, match="hysteresis_soc_span"):
        GAMMA5.with_changes(hysteresis_soc_span=1.5)
    assert LmnStructure.from_dict(GAMMA5_LOWPASS.to_dict()) == GAMMA5_LOWPASS
    assert "hysteresis_soc_span" not in GAMMA5.to_dict()  # older files keep their form


def test_the_plant_pack_and_the_doe_refuse_a_model_with_it():
    from nrmm.battery.doe.fisher import design_frame
    from nrmm.battery.models.cell import LmnCellModel
    from nrmm.battery.models.structures import PartitionTerm
    from nrmm.powertrain.lmn_cell_step import StreamingCell

    from .conftest import LOCAL_ECM, synthetic_cell

    structure = LOCAL_ECM.with_changes(
        partitions=(*LOCAL_ECM.partitions, PartitionTerm("hyst", 0.05, cuts=(0.0,),
                                                         splittable=False)),
        n_local_models=2, hysteresis_soc_span=0.01,
    )  # fmt: skip
    model = LmnCellModel(structure, refine_iterations=0, coulombic_efficiency=1.0)
    model.fit(synthetic_cell(duration_s=300.0))
    with pytest.raises(ValueError, match="hysteresis_soc_span"):
        StreamingCell(model)
    with pytest.raises(ValueError, match="driven by the charge"):
        design_frame(model, np.zeros(50), 0.5)
