"""The runner with the hybrid plant and a strategy plugged in through the interface."""

import numpy as np
import pytest

from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import Observation, Strategy, simulate


class LoadSharing:
    """A test strategy: engine holds 60 kW, the ISG covers the rest; P-control on 1300 rpm."""

    name = "test-sharing"

    def reset(self, plant, first):
        self.plant = plant
        return 136.0

    def step(self, obs: Observation):
        w = obs.speed_rad_s
        demand = obs.load_power_W / w + 60.0 * (136.0 - w)
        t_ice = min(60e3 / w, demand)
        return t_ice, demand - t_ice


@pytest.fixture(scope="module")
def run():
    plant = ParallelHybridPlant()
    assert isinstance(LoadSharing(), Strategy)
    return plant, simulate(reference_cycle(1), LoadSharing(), plant, n_repeats=2)


@pytest.mark.slow
def test_hybrid_run_reports_battery_quantities(run):
    _, result = run
    s = result.summary
    assert not s["stalled"]
    assert s["strategy"] == "test-sharing"
    assert 0.05 < s["eec_share"] < 0.9
    assert s["delta_soc"] < 0  # the ISG covers the peaks from the battery
    t = result.table
    assert t["voltage_V"].between(500, 720).all()
    assert np.isfinite(t["soc"]).all()


@pytest.mark.slow
def test_battery_energy_equals_isg_shaft_energy_plus_map_losses(run):
    plant, result = run
    t = result.table
    w, torque = t["speed_rad_s"].to_numpy(), t["torque_isg_Nm"].to_numpy()
    terminal = np.sum(-t["voltage_V"].to_numpy() * t["current_A"].to_numpy()) * 0.01
    shaft = np.sum(torque * w) * 0.01
    eta = plant.isg.efficiency(w, torque)
    mech = torque * w
    loss = np.where(mech >= 0, mech * (1 / eta - 1), -mech * (1 - eta))
    # the LMN pack delivers the requested power up to its validities' change within a step
    # (solved at frozen validities, docs/powertrain.md): 1e-9 on the ECM pack, 1e-5 here
    assert terminal == pytest.approx(shaft + np.sum(loss) * 0.01, rel=1e-5)
    assert np.sum(loss) > 0


def test_soc_follows_coulomb_counting(run):
    plant, result = run
    t = result.table
    current = t["current_A"].to_numpy()[:-1]
    # the LMN pack counts charge per cell class (its cell model's coulombic efficiency, the
    # class's capacity) and reports the mean SoC over the series positions
    pack = plant.pack
    eta = np.where(current > 0, pack.cell_step.coulombic_efficiency, 1.0)
    charge_As = np.sum(eta * current) * 0.01 / plant.config.battery.n_parallel
    classes = pack.cell_classes
    weights = np.array([c.n_series for c in classes], float) / plant.config.battery.n_series
    capacity_As = (
        3600.0 * pack.cell_step.capacity_Ah * np.array([c.capacity_factor for c in classes])
    )
    expected = t["soc"].iloc[0] + charge_As * np.sum(weights / capacity_As)
    assert t["soc"].iloc[-1] == pytest.approx(expected, abs=1e-12)
