"""Map interpolation: grid points equal the data, scalar and vector paths agree."""

import numpy as np
import pandas as pd
import pytest

from nrmm.powertrain import Engine, Isg
from nrmm.powertrain.maps import Curve, GridMap, read_package_csv


@pytest.fixture(scope="module")
def engine():
    return Engine()


@pytest.fixture(scope="module")
def isg():
    return Isg()


K_POWER = 290 / 205.7  # rated / source power
S_SPEED = 2000 / 2180  # rated / source rated speed
K_TORQUE = K_POWER / S_SPEED


def test_engine_fuel_map_equals_scaled_data_at_measured_grid_points(engine):
    # above the low-load boundary the map is the data at the similarity-scaled grid points
    data = read_package_csv("engine", "cat3126e_maps.csv")
    lim = read_package_csv("engine", "cat3126e_limits.csv")
    full = np.interp(data["speed_rad_s"], lim["speed_rad_s"], lim["max_torque_Nm"])
    rows = data[data["torque_Nm"] >= 0.25 * full]
    w = S_SPEED * rows["speed_rad_s"].to_numpy()
    got = engine.fuel_rate_g_s(w, K_TORQUE * rows["torque_Nm"].to_numpy())
    np.testing.assert_allclose(got, K_POWER * rows["fuel_g_s"].to_numpy(), rtol=1e-12)


def test_raw_emission_maps_equal_data_at_grid_points(engine):
    data = read_package_csv("engine", "cat3126e_maps.csv")
    w = S_SPEED * data["speed_rad_s"].to_numpy()
    t = K_TORQUE * data["torque_Nm"].to_numpy()
    for species in ("hc", "co", "nox"):
        np.testing.assert_allclose(
            engine.raw_maps[species](w, t),
            K_POWER * data[f"{species}_g_s"],
            rtol=1e-12,
            atol=1e-12,
        )


def test_isg_efficiency_equals_data_at_scaled_grid_points(isg):
    data = read_package_csv("isg", "uqm_pm100_eff.csv")
    w = 0.5 * data["speed_rad_s"].to_numpy()
    t = 2.4 * data["torque_Nm"].to_numpy()
    np.testing.assert_allclose(isg.efficiency(w, t), data["efficiency"].to_numpy(), rtol=1e-12)


def test_engine_full_load_equals_scaled_limits_where_not_power_limited(engine):
    lim = read_package_csv("engine", "cat3126e_limits.csv")
    w = S_SPEED * lim["speed_rad_s"].to_numpy()
    expected = np.minimum(K_TORQUE * lim["max_torque_Nm"].to_numpy(), 215e3 / w)
    np.testing.assert_allclose(engine.max_torque_Nm(w), expected, rtol=1e-12)


def test_scalar_and_vector_paths_agree_and_bilinear_is_exact_on_planes():
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.uniform(0.5, 2.0, 12))
    y = np.cumsum(rng.uniform(0.5, 2.0, 9))
    z = 3.0 + 2.0 * x[:, None] - 0.5 * y[None, :]  # a plane: bilinear reproduces it exactly
    grid = GridMap(x, y, z)
    xq = rng.uniform(x[0], x[-1], 200)
    yq = rng.uniform(y[0], y[-1], 200)
    np.testing.assert_allclose(grid(xq, yq), 3.0 + 2.0 * xq - 0.5 * yq, rtol=1e-12)
    scalar = np.array([grid.scalar(a, b) for a, b in zip(xq, yq, strict=True)])
    np.testing.assert_allclose(scalar, grid(xq, yq), rtol=1e-12)
    # edges are held, not extrapolated
    assert grid.scalar(x[0] - 10, y[0] - 10) == pytest.approx(z[0, 0])
    assert grid(x[-1] + 5, y[-1] + 5) == pytest.approx(z[-1, -1])
    curve = Curve(x, 2 * x)
    assert curve.scalar(x[-1] + 3) == pytest.approx(2 * x[-1])
    np.testing.assert_allclose([curve.scalar(v) for v in xq], curve(xq), rtol=1e-12)


def test_bad_maps_are_refused():
    with pytest.raises(ValueError, match="strictly increasing"):
        GridMap(np.array([1.0, 1.0]), np.array([0.0, 1.0]), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="expected shape"):
        GridMap(np.array([0.0, 1.0]), np.array([0.0, 1.0]), np.zeros((3, 2)))
    table = pd.DataFrame({"a": [0, 0, 1], "b": [0, 1, 0], "c": [1.0, 2.0, 3.0]})
    with pytest.raises(ValueError, match="does not fill"):
        GridMap.from_long_table(table, "a", "b", "c")
