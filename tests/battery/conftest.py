"""A small synthetic cell with known OCV, internal resistance and one RC element."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.models.features import lowpass_column
from nrmm.battery.models.lmn import InputTerm
from nrmm.battery.models.structures import LmnStructure, PartitionTerm

CAPACITY_AH = 2.0
DT = 0.1

# One local equivalent circuit (OCV(SoC) + R i + one low pass, no output feedback): the smallest
# LMN structure the cell-model tests fit on ``synthetic_cell`` records.
LOCAL_ECM = LmnStructure(
    "local-ecm-test",
    inputs=(
        InputTerm("soc_counted", 0),
        InputTerm("current_A", 0),
        InputTerm(lowpass_column(5.0), 0),
    ),
    partitions=(PartitionTerm("soc_counted", 0.6),),
    output_order=0,
    n_local_models=1,
    lowpass_time_constants_s=(5.0,),
)


def ocv(soc):
    return 3.3 + 0.8 * soc


def synthetic_cell(
    duration_s=6000.0, seed=0, temperature_degC=25.0, r_charge=0.025, r_discharge=0.025
):
    """v = OCV(s) + R(sign) i + v_rc, τ_rc = 5 s, R_rc = 10 mΩ; current positive charges."""
    rng = np.random.default_rng(seed)
    n = int(duration_s / DT)
    levels = rng.uniform(-8.0, 6.0, n // 20 + 1)
    levels[rng.uniform(size=levels.size) < 0.2] = 0.0
    i = np.repeat(levels, 20)[:n]
    i[:50] = 0.0
    soc = 0.8 + np.r_[0.0, np.cumsum(i[1:])] * DT / 3600.0 / CAPACITY_AH
    alpha = np.exp(-DT / 5.0)
    v_rc = np.zeros(n)
    for k in range(1, n):
        v_rc[k] = alpha * v_rc[k - 1] + 0.01 * (1 - alpha) * i[k]
    r = np.where(i >= 0.0, r_charge, r_discharge)
    v = ocv(soc) + r * i + v_rc
    table = pd.DataFrame(
        {
            "time_s": np.arange(n) * DT,
            "current_A": i,
            "voltage_V": v,
            "temperature_degC": temperature_degC,
            "soc": soc,
        }
    )
    table.attrs["capacity_Ah"] = CAPACITY_AH
    return table


@pytest.fixture(scope="session")
def cell_table():
    return synthetic_cell()
