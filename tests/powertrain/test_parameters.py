"""Configuration: the shipped TOML reproduces Table 5.1 and bad input is refused."""

import math

import pytest

from nrmm.powertrain import load_powertrain_config
from nrmm.powertrain.parameters import BatteryParameters, EngineParameters


def test_shipped_config_reproduces_table_5_1():
    cfg = load_powertrain_config()
    assert cfg.dt_s == 0.01
    assert cfg.shaft.inertia_kg_m2 == 10.0
    assert cfg.shaft.speed_min_rad_s == pytest.approx(1000 * 2 * math.pi / 60)
    assert cfg.shaft.speed_max_rad_s == pytest.approx(2000 * 2 * math.pi / 60)
    assert cfg.engine.max_power_W == 215e3
    assert cfg.engine.tau_s == 0.1
    assert cfg.engine.power_scale == pytest.approx(290 / 205.7)
    assert cfg.engine.speed_scale == pytest.approx(2000 / 2180)
    assert cfg.engine.torque_scale == pytest.approx(290 / 205.7 * 2180 / 2000)
    assert cfg.isg.tau_s == 0.05
    assert cfg.isg.peak_power_W == 120e3
    b = cfg.battery
    assert (b.current_min_A, b.current_max_A) == (-200.0, 200.0)
    assert (b.voltage_min_V, b.voltage_max_V) == (550.0, 700.0)
    assert (b.soc_min, b.soc_max) == pytest.approx((0.2, 0.8))
    assert b.capacity_Ah == 8.8
    assert (b.n_series, b.n_parallel) == (192, 2)
    assert b.cell_heat_capacity_J_K == 833.34
    assert b.cell_heat_transfer_W_K == 3.686
    c = cfg.controller
    assert (c.dt_master_s, c.horizon_master, c.horizon_slave) == (0.25, 100, 25)
    assert c.q_master == (0.1, 10.0)
    assert (c.r_master, c.q_slave, c.r_slave, c.r_tilde_slave) == (
        0.01,
        100.0,
        (10.0, 2.0),
        (0.5, 1.0),
    )


def test_unknown_key_is_refused(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[engine]\nrated_power_kw = 290\n")
    with pytest.raises(ValueError, match="rated_power_kw"):
        load_powertrain_config(path)


def test_unknown_section_and_bad_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[motor]\nx = 1\n")
    with pytest.raises(ValueError, match="unknown sections"):
        load_powertrain_config(path)
    path.write_text("[engine\n")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_powertrain_config(path)


def test_values_are_converted_and_validated(tmp_path):
    path = tmp_path / "cfg.toml"
    path.write_text("[shaft]\nspeed_min_rpm = 1200\n[battery]\nsoc_min_percent = 30\n")
    cfg = load_powertrain_config(path)
    assert cfg.shaft.speed_min_rad_s == pytest.approx(1200 * 2 * math.pi / 60)
    assert cfg.battery.soc_min == pytest.approx(0.3)
    path.write_text("[shaft]\nspeed_min_rpm = 2500\n")
    with pytest.raises(ValueError, match="speed_min_rad_s < speed_max_rad_s"):
        load_powertrain_config(path)


@pytest.mark.parametrize(
    ("cls", "kwargs", "match"),
    [
        (EngineParameters, {"tau_s": 0.0}, "tau_s"),
        (EngineParameters, {"max_power_W": 300e3}, "max_power_W"),
        (EngineParameters, {"soot_transient_gain": -1.0}, "soot_transient_gain"),
        (BatteryParameters, {"capacity_Ah": 4.4}, "capacity_Ah"),
        (BatteryParameters, {"n_series": 0}, "n_series"),
        (BatteryParameters, {"charge_efficiency": 1.5}, "charge_efficiency"),
    ],
)
def test_dataclasses_validate(cls, kwargs, match):
    with pytest.raises(ValueError, match=match):
        cls(**kwargs)


@pytest.mark.parametrize(
    ("line", "match"),
    [
        ("torque_gradient_max_Nm_s = 0.0", "controller.torque_gradient_max_Nm_s"),
        ("torque_gradient_max_Nm_s = -500.0", "controller.torque_gradient_max_Nm_s"),
        ("torque_gradient_max_Nm_s = nan", "controller.torque_gradient_max_Nm_s"),
        ('torque_gradient_max_Nm_s = "fast"', "controller.torque_gradient_max_Nm_s"),
        ('phlegmatisation = "relaxed"', "controller.phlegmatisation"),
        ("slave_move_weight_divisor = 0.0", "controller.slave_move_weight_divisor"),
        ("slave_move_weight_divisor = nan", "controller.slave_move_weight_divisor"),
    ],
)
def test_bad_torque_rate_settings_are_refused_naming_the_key(tmp_path, line, match):
    path = tmp_path / "machine.toml"
    path.write_text(f"[controller]\n{line}\n")
    with pytest.raises(ValueError, match=match):
        load_powertrain_config(path)


def test_the_testbed_rate_rule_is_the_default_and_constant_is_selectable(tmp_path):
    assert load_powertrain_config().controller.phlegmatisation == "testbed"
    path = tmp_path / "machine.toml"
    path.write_text('[controller]\nphlegmatisation = "constant"\ntorque_gradient_max_Nm_s = 800\n')
    c = load_powertrain_config(path).controller
    assert (c.phlegmatisation, c.torque_gradient_max_Nm_s) == ("constant", 800.0)
