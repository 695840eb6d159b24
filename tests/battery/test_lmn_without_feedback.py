"""Networks without output feedback (n = 0) on low-passed currents: a local equivalent circuit.

The synthetic cell of ``conftest`` is ``v = OCV(s) + R i + v_rc`` with one RC element of
``τ = 5 s``; a network on ``[SoC, i, i_5s]`` holds it exactly, so its parameters, its steady
state and its free run have analytic answers.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.models.cell import LmnCellModel, trim_training_rests
from nrmm.battery.models.features import lowpass_column, lowpass_current
from nrmm.battery.models.interpret import steady_state
from nrmm.battery.models.io import load_model, save_model
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.structures import (
    PANASONIC_18650PF,
    PANASONIC_18650PF_SOC,
    LmnStructure,
)

from .conftest import DT, LOCAL_ECM, ocv, synthetic_cell


@pytest.fixture(scope="module")
def local_ecm(cell_table):
    return LmnCellModel(
        LOCAL_ECM, refine_iterations=0, regularization=0.0, coulombic_efficiency=1.0
    ).fit(cell_table)


def test_lowpass_current_is_the_first_order_step_response():
    i = np.r_[0.0, np.ones(200)]
    tau = 2.0
    alpha = np.exp(-DT / tau)
    expected = np.r_[0.0, 1.0 - alpha ** np.arange(1, 201)]
    np.testing.assert_allclose(lowpass_current(i, DT, tau), expected, rtol=1e-12, atol=1e-15)


@pytest.mark.slow
def test_network_recovers_the_equivalent_circuit_exactly(local_ecm, cell_table):
    net = local_ecm.network_
    v_low, v_high = net.scalers["voltage_V"]
    span_v = v_high - v_low
    theta = net.theta[0]
    slices = net.parameter_slices()
    gains = {}
    for column in ("soc_counted", "current_A", lowpass_column(5.0)):
        low, high = net.scalers[column]
        gains[column] = float(theta[slices[column]][0]) * span_v / (high - low)
    assert gains["soc_counted"] == pytest.approx(0.8, rel=1e-6)  # OCV slope, V per SoC
    assert gains["current_A"] == pytest.approx(0.025, rel=1e-6)  # R0
    assert gains[lowpass_column(5.0)] == pytest.approx(0.01, rel=1e-6)  # R1
    err = local_ecm.simulate(cell_table) - cell_table["voltage_V"].to_numpy()
    assert np.max(np.abs(err)) < 1e-7


@pytest.mark.slow
def test_free_run_equals_the_one_step_prediction_without_feedback(local_ecm):
    check = synthetic_cell(seed=2, duration_s=600.0)
    np.testing.assert_allclose(local_ecm.simulate(check), local_ecm.predict(check), atol=1e-12)


@pytest.mark.slow
def test_steady_state_counts_the_lowpassed_current_as_current(local_ecm):
    soc = np.array([0.3, 0.6, 0.9])
    for branch in (-1.0, 1.0):
        state = steady_state(local_ecm, soc, 25.0, branch)
        np.testing.assert_allclose(state["r_int_ohm"], 0.035, rtol=1e-5)  # R0 + R1
        np.testing.assert_allclose(state["voltage_V"], ocv(soc), atol=1e-6)


@pytest.mark.slow
def test_model_file_round_trip_keeps_the_filters(local_ecm, tmp_path):
    path = save_model(local_ecm, tmp_path / "local_ecm.json")
    loaded = load_model(path)
    assert loaded.structure_.lowpass_time_constants_s == (5.0,)
    check = synthetic_cell(seed=3, duration_s=300.0)
    np.testing.assert_array_equal(loaded.simulate(check), local_ecm.simulate(check))


def test_a_filter_column_without_its_time_constant_is_refused():
    with pytest.raises(ValueError, match=r"current_lp_7s.*lowpass_time_constants_s"):
        LOCAL_ECM.with_changes(inputs=(*LOCAL_ECM.inputs, InputTerm(lowpass_column(7.0), 0)))
    with pytest.raises(ValueError, match="distinct positive"):
        LOCAL_ECM.with_changes(lowpass_time_constants_s=(5.0, -1.0))


@pytest.mark.parametrize("preset", [PANASONIC_18650PF, PANASONIC_18650PF_SOC])
def test_panasonic_presets_are_networks_without_feedback(preset):
    assert preset.output_order == 0 and not preset.uses_relaxation
    filters = [t.column for t in preset.inputs if t.column.endswith("s")]
    assert filters == [lowpass_column(t) for t in preset.lowpass_time_constants_s]
    assert all(p.splittable for p in preset.partitions)
    round_trip = LmnStructure.from_dict(preset.to_dict())
    assert round_trip == preset


def _pulse_test(rest_s=1200.0, pulses=(-5.0, 3.0, -8.0, 6.0, -2.0, 4.0)):
    """The conftest cell under 10 s pulses, each followed by ``rest_s`` of rest."""
    steps = [np.zeros(100)]
    for level in pulses:
        steps += [np.full(100, level), np.zeros(int(rest_s / DT))]
    i = np.concatenate(steps)
    soc = 0.5 + np.r_[0.0, np.cumsum(i[1:])] * DT / 3600.0 / 2.0
    alpha = np.exp(-DT / 5.0)
    v_rc = np.zeros(i.size)
    for k in range(1, i.size):
        v_rc[k] = alpha * v_rc[k - 1] + 0.01 * (1 - alpha) * i[k]
    table = pd.DataFrame(
        {
            "time_s": np.arange(i.size) * DT,
            "current_A": i,
            "voltage_V": ocv(soc) + 0.025 * i + v_rc,
            "temperature_degC": 25.0,
            "soc": soc,
        }
    )
    table.attrs["capacity_Ah"] = 2.0
    return table


def test_trimmed_rests_keep_the_hysteresis_state_and_the_soc():
    table = _pulse_test()
    table.attrs["hysteresis_start"] = -1.0
    pieces = trim_training_rests([table], rest_keep_s=300.0)
    assert len(pieces) == 7  # a piece per pulse, then the final rest's last 10 s
    # the state before each piece is the sign of the last pulse before it
    assert [p.attrs["hysteresis_start"] for p in pieces] == [-1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0]
    assert sum(len(p) for p in pieces) < 0.3 * len(table)


@pytest.mark.slow
def test_a_fit_on_trimmed_rests_still_recovers_the_circuit():
    """The cut rests carry no state (5 s RC, 1200 s rests): the trimmed pulse test still holds
    the circuit exactly, so the free run on the whole, untrimmed test is exact."""
    table = _pulse_test()
    model = LmnCellModel(
        LOCAL_ECM, refine_iterations=0, regularization=0.0, coulombic_efficiency=1.0
    ).fit([table, synthetic_cell(duration_s=600.0, seed=3)])
    assert model.training_["n_records"] == 8
    y = table["voltage_V"].to_numpy()
    np.testing.assert_allclose(model.simulate(table)[1:], y[1:], atol=1e-6)
