"""An OCV curve in Q: its column, the structure's checks, and a cell whose OCV has a knee
recovered exactly by one local model, with its analytic steady state."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.features import (
    OCV_COLUMN,
    add_features,
    coulomb_count,
    ocv_curve_value,
)
from nrmm.battery.models.interpret import steady_state
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.structures import LmnStructure, PartitionTerm

CAP = 2.0
DT = 0.1
SOC_POINTS = np.linspace(0.0, 1.0, 201)


def _ocv(soc):
    """An OCV with a knee at the empty end: 3.3 + 0.9 s - 0.5 e^{-s/0.04}."""
    return 3.3 + 0.9 * soc - 0.5 * np.exp(-np.asarray(soc) / 0.04)


CURVE = (tuple(SOC_POINTS), tuple(_ocv(SOC_POINTS)))


def test_the_curve_is_read_linearly_between_its_points_and_held_beyond():
    curve = ((0.0, 0.5, 1.0), (3.0, 3.5, 4.5))
    np.testing.assert_allclose(
        ocv_curve_value([-0.1, 0.0, 0.25, 0.75, 1.2], curve), [3.0, 3.0, 3.25, 4.0, 4.5]
    )
    i = np.r_[0.0, np.full(99, -3.0)]
    table = pd.DataFrame({"time_s": np.arange(100) * DT, "current_A": i})
    out = add_features(table, DT, CAP, 0.8, None, ocv_curve=curve)
    expected = ocv_curve_value(coulomb_count(i, DT, CAP, 0.8), curve)
    np.testing.assert_allclose(out[OCV_COLUMN], expected)


def _structure(curve=CURVE, soc_term=False):
    soc = (InputTerm("soc_counted", 0),) if soc_term else ()
    return LmnStructure(
        "ocv-test",
        inputs=(*soc, InputTerm(OCV_COLUMN, 0), InputTerm("current_A", 0)),
        partitions=(PartitionTerm("soc_counted", 0.6),),
        output_order=0,
        n_local_models=1,
        ocv_curve=curve,
    )


@pytest.mark.parametrize(
    "curve, message",
    [
        (None, "ocv_curve_V needs ocv_curve"),
        (((0.0, 0.5), (3.0,)), "2 SoC points, 1 voltages"),
        (((0.0, 0.5, 0.4), (3.0, 3.5, 3.6)), "SoC strictly increasing"),
        (((0.0, 1.0), (3.0, float("nan"))), "finite numbers"),
        ("flat", "expected \\(SoC points, volts\\)"),
    ],
)
def test_a_bad_or_missing_curve_is_refused_naming_the_field(curve, message):
    with pytest.raises(ValueError, match=message):
        _structure(curve)


def test_the_curve_round_trips_and_a_structure_without_one_keeps_its_old_form():
    structure = _structure()
    assert LmnStructure.from_dict(structure.to_dict()) == structure
    plain = LmnStructure(
        "plain",
        inputs=(InputTerm("soc_counted", 0),),
        partitions=(PartitionTerm("soc_counted", 0.6),),
    )
    assert "ocv_curve" not in plain.to_dict()


def _cell(seed=0, n=30_000):
    """A discharge from SoC 0.5 to about 0 in pulses: v = OCV(s) + 0.02 i."""
    rng = np.random.default_rng(seed)
    i = np.repeat(-rng.uniform(0.0, 6.0, n // 50 + 1), 50)[:n]
    i[0] = 0.0
    i *= 0.5 * 3600.0 * CAP / (DT * -i.sum())  # ends empty
    soc = coulomb_count(i, DT, CAP, 0.5, 1.0)
    table = pd.DataFrame(
        {
            "time_s": np.arange(n) * DT,
            "current_A": i,
            "voltage_V": _ocv(soc) + 0.02 * i,
            "temperature_degC": 25.0,
        }
    )
    table.attrs |= {"capacity_Ah": CAP, "soc_start": 0.5}
    return table


SETTINGS = {"refine_iterations": 0, "regularization": 0.0, "coulombic_efficiency": 1.0}


@pytest.mark.slow
def test_one_local_model_on_the_curve_recovers_a_knee_that_an_affine_soc_term_misses():
    table = _cell()
    v = table["voltage_V"].to_numpy()
    on_curve = LmnCellModel(_structure(), **SETTINGS).fit(table)
    # the curve's points are 0.005 apart: its linear interpolation errs by < 0.3 mV at the knee
    assert np.max(np.abs(on_curve.simulate(table) - v)) < 1e-3
    affine = LmnStructure(
        "affine",
        inputs=(InputTerm("soc_counted", 0), InputTerm("current_A", 0)),
        partitions=(PartitionTerm("soc_counted", 0.6),),
        output_order=0,
        n_local_models=1,
    )
    without = LmnCellModel(affine, **SETTINGS).fit(table)
    assert np.sqrt(np.mean((without.simulate(table) - v) ** 2)) > 1e-2
    soc = np.array([0.02, 0.1, 0.4])
    state = steady_state(on_curve, soc, 25.0, -1.0)
    np.testing.assert_allclose(state["r_int_ohm"], 0.02, rtol=1e-3)  # the interpolated curve
    np.testing.assert_allclose(state["voltage_V"], _ocv(soc), atol=1e-3)


def test_the_shipped_panasonic_curve_is_the_mean_of_the_c20_branches():
    """The package's curve against its recomputation from the C/20 test (the committed copy of
    the measured file; tools/panasonic_ocv_curve.py writes the shipped one)."""
    from nrmm.battery.models.ocv_curve import PANASONIC_OCV_CURVE_FILE, read_ocv_curve
    from nrmm.battery.models.structures import PANASONIC_18650PF
    from nrmm.signals import c20_ocv_branches, read_measurement
    from tests.conftest import PANASONIC_EXCERPTS

    soc, volts = read_ocv_curve(PANASONIC_OCV_CURVE_FILE)
    assert PANASONIC_18650PF.ocv_curve == (soc, volts)
    table = read_measurement(PANASONIC_EXCERPTS / "25degC_C20_OCV.mat")
    branches = c20_ocv_branches(table, np.asarray(soc))
    np.testing.assert_allclose(volts, branches["mean_V"], atol=1e-5)
    assert np.all(branches["discharge_V"] <= branches["charge_V"])  # the branches' order
    assert np.all(np.diff(volts) > 0.0)


@pytest.mark.parametrize(
    "text, message",
    [
        ("soc,volts\n0,3\n1,4\n", "missing column\\(s\\) \\['ocv_V'\\]"),
        ("soc,ocv_V\n0,3\n", "at least two rows"),
        ("soc,ocv_V\n0,3\n0.5,x\n1,4\n", "at least two rows of numbers"),
        ("soc,ocv_V\n0.5,3\n0.2,4\n", "soc: expected strictly increasing"),
    ],
)
def test_a_bad_curve_file_names_the_file_and_the_problem(tmp_path, text, message):
    from nrmm.battery.models.ocv_curve import read_ocv_curve

    path = tmp_path / "curve.csv"
    path.write_text(text)
    with pytest.raises(ValueError, match=f"curve.csv: .*{message}"):
        read_ocv_curve(path)


def test_a_written_curve_reads_back(tmp_path):
    from nrmm.battery.models.ocv_curve import read_ocv_curve, write_ocv_curve

    path = tmp_path / "curve.csv"
    write_ocv_curve(path, ((0.0, 0.5, 1.0), (3.0, 3.6, 4.2)), source="a test\nof two lines")
    assert path.read_text().startswith("# a test of two lines\nsoc,ocv_V\n")
    assert read_ocv_curve(path) == ((0.0, 0.5, 1.0), (3.0, 3.6, 4.2))
