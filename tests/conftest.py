"""Shared fixtures: the committed data excerpts and, where present, the full shared data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

DATA = Path(__file__).parent / "data"
PANASONIC_EXCERPTS = DATA / "panasonic-18650pf"
SHARED_CELLS = (
    Path(__file__).resolve().parents[2] / "shared" / "data" / "cells" / "panasonic-18650pf"
)


@pytest.fixture(scope="session")
def lab_cache(tmp_path_factory):
    """One lab cache for the whole test session, so the capacity check runs once."""
    from nrmm.lab.runs import RunCache

    return RunCache(tmp_path_factory.mktemp("lab-cache"))


@pytest.fixture(scope="session")
def check(lab_cache):
    """The capacity check of the default virtual cell (about 20 s, once per session)."""
    from nrmm.lab.runs import cached_capacity_check

    return cached_capacity_check(cache=lab_cache)


@pytest.fixture
def simple_table() -> pd.DataFrame:
    """A valid 10 Hz measurement table of a cell discharging at 1 A for 10 s."""
    t = np.arange(101) * 0.1
    return pd.DataFrame(
        {
            "time_s": t,
            "current_A": np.full_like(t, -1.0),
            "voltage_V": 3.6 - 0.01 * t,
            "temperature_degC": np.full_like(t, 25.0),
        }
    )


def shared_file(relative: str) -> Path:
    """A file of the full shared cell data; the test is skipped where it is not present."""
    path = SHARED_CELLS / relative
    if not path.exists():
        pytest.skip(f"full shared data not present: {path}")
    return path


def ecm_config():
    """The shipped machine with the series-resistance (ECM) pack in the plant.

    Tests of controller algebra use it: there the plant's pack and the controllers' pack are
    the same closed-form model, so an expectation can be written from its V_0 and R.
    """
    from dataclasses import replace

    from nrmm.powertrain import PowertrainConfig

    config = PowertrainConfig()
    return replace(config, battery=config.battery.with_pack_model("ecm"))


def ecm_machine_text() -> str:
    """The shipped machine file with the ECM pack (the LMN-only cell classes emptied)."""
    import re

    from nrmm.powertrain.parameters import default_machine_text

    text = default_machine_text().replace('pack_model = "lmn"', 'pack_model = "ecm"')
    return re.sub(r"^(cell_class_\w+) = \[[^\]]*\]", r"\1 = []", text, flags=re.M)


def identical_cells_config():
    """The shipped machine with identical cells (no cell classes): one cell stands for all,
    so an estimator on the plant's cell model sees exactly the plant."""
    from dataclasses import replace

    from nrmm.powertrain import PowertrainConfig

    config = PowertrainConfig()
    battery = replace(
        config.battery,
        cell_class_n_series=(),
        cell_class_capacity_factors=(),
        cell_class_resistance_factors=(),
    )
    return replace(config, battery=battery)


def ecm_plant(**kwargs):
    """A :class:`~nrmm.powertrain.ParallelHybridPlant` of :func:`ecm_config`."""
    from nrmm.powertrain import ParallelHybridPlant

    return ParallelHybridPlant(ecm_config(), **kwargs)
