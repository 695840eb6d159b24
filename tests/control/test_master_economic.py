"""Economic master cost: convex fits against the maps, the QP's cost against a direct evaluation,
the limiting cases of free and of held charge, the parameters' checks."""

import dataclasses

import numpy as np
import pytest

from nrmm.control.mpc.master import MasterContext, MasterMpcParameters, build_master_qp
from nrmm.control.mpc.master_economic import (
    EconomicCostModel,
    economic_cost_terms,
    fit_convex_quadratic,
)
from nrmm.control.mpc.master_model import battery_table, linearize
from nrmm.control.mpc.qp import make_qp_solver
from nrmm.powertrain import PowertrainConfig
from nrmm.powertrain.pack import PackState
from nrmm.powertrain.parameters import ControllerParameters
from tests.conftest import ecm_plant

ECONOMIC = MasterMpcParameters(cost="economic")


@pytest.fixture(scope="module")
def plant():
    return ecm_plant()  # controller algebra against the closed-form pack


@pytest.fixture(scope="module")
def model(plant):
    return EconomicCostModel.from_plant(plant, 0.5)


def test_convex_fit_recovers_a_convex_parabola_and_flattens_a_concave_one():
    x = np.linspace(-2.0, 3.0, 40)
    c, res = fit_convex_quadratic(x, 1.0 - 2.0 * x + 0.5 * x * x)
    np.testing.assert_allclose(c, [1.0, -2.0, 0.5], atol=1e-10)
    assert np.abs(res).max() < 1e-10
    y = 1.0 + x - 0.3 * x * x  # concave: the constrained optimum is the straight line
    c, _ = fit_convex_quadratic(x, y)
    line = np.polyfit(x, y, 1)
    np.testing.assert_allclose(c, [line[1], line[0], 0.0], atol=1e-12)


def test_fuel_model_matches_the_map_within_its_scatter_and_is_convex(plant, model):
    engine, fuel = plant.engine, model.fuel
    rng = np.random.default_rng(3)
    lo, hi = fuel.speed_rad_s[0], fuel.speed_rad_s[-1]
    for w in rng.uniform(lo, hi, 12):
        t = rng.uniform(0.0, float(engine.max_torque_Nm(w)), 50)
        error = np.abs(fuel(w, t) - engine.fuel_rate_g_s(w, t))
        # between grid speeds the coefficients are interpolated: allow the neighbours' scatter
        i = int(np.searchsorted(fuel.speed_rad_s, w))
        scatter = fuel.max_abs[max(i - 1, 0) : i + 1].max()
        assert error.max() <= 1.2 * scatter + 0.02
        full = float(engine.fuel_rate_g_s(w, float(engine.max_torque_Nm(w))))
        assert error.max() <= 0.06 * full  # a few per cent of the full-load flow
    assert np.all(fuel.coefficients[:, 2] >= 0.0)
    t = np.linspace(0.0, 1500.0, 31)
    for w in np.linspace(lo, hi, 9):
        assert np.all(np.diff(fuel(w, t), 2) >= -1e-12)  # convex in torque


def test_charge_model_follows_the_pack_and_is_convex(plant, model):
    c = plant.config.battery
    state = PackState(0.5, c.initial_degC)
    charge = model.charge
    for w in (110.0, 150.0, 200.0):
        t = np.linspace(-300.0, 300.0, 13)
        power = plant.isg.electrical_power_W(w, t)
        current = np.array([plant.pack.current_for_power_A(state, float(p))[0] for p in power])
        eta = np.where(current > 0, c.charge_efficiency, c.discharge_efficiency)
        direct = -eta * current / (c.capacity_Ah * 3600.0)
        np.testing.assert_allclose(charge(w, t), direct, atol=1.2 * charge.scatter_at(w))
        assert charge(w, 300.0) > 0 > charge(w, -300.0)  # motoring draws, generating stores
    assert np.all(charge.coefficients[:, 2] >= 0.0)
    assert model.reference_voltage_V == pytest.approx(plant.pack.open_circuit_voltage_V(state))


def _problem(plant, params, soc=0.5, load_W=80e3, torque_prev=400.0):
    ctx = MasterContext.build(params, plant)
    table = battery_table(plant.pack, 25.0)
    load = np.full(params.n_p, load_W)
    w = np.interp(load, ctx.line.power_W, ctx.line.speed_rad_s)
    z = load / w
    lin = linearize(ctx.fit, table, 8.8, (0.99, 1.0), soc, 630.0, w, z - load / w, ctx.steps_s)
    qp = build_master_qp(ctx, lin, table, soc, z, load_W / 140.0, torque_prev)
    return ctx, lin, z, qp


@pytest.mark.parametrize("soc_weight_g", [0.0, 0.7])
def test_qp_cost_equals_the_direct_economic_cost(plant, soc_weight_g):
    params = dataclasses.replace(ECONOMIC, terminal_weight_g=3.0, soc_weight_g=soc_weight_g)
    ctx, lin, z, qp = _problem(plant, params)
    model, steps, n = ctx.economic, ctx.steps_s, params.n_c
    H, q = economic_cost_terms(model, params, lin.speed_rad_s, lin.voltage_V, steps, z, 400.0,
                               qp.f, qp.Phi_u)  # fmt: skip

    def direct(du):  # J_e of the module docstring, term by term
        u = 400.0 + np.cumsum(du)
        fuel = np.sum(steps * model.fuel(lin.speed_rad_s, u))
        scale = model.reference_voltage_V / lin.voltage_V
        charge = np.sum(steps * scale * model.charge(lin.speed_rad_s, z - u))
        soc_end = qp.f[-1] + qp.Phi_u[-1] @ du
        terminal = params.terminal_weight_g * (100.0 * (soc_end - params.soc_target)) ** 2
        soc = qp.f + qp.Phi_u @ du
        along = params.soc_weight_g * np.sum(steps * (100.0 * (soc - params.soc_target)) ** 2)
        moves = params.move_weight_g * np.sum(du * du)
        return fuel + params.charge_value_g * charge + terminal + along + moves

    rng = np.random.default_rng(5)
    base = rng.normal(0.0, 20.0, n)
    for _ in range(3):
        d = rng.normal(0.0, 20.0, n)
        expected = direct(base + d) - direct(base)  # exact for a quadratic
        model_change = d @ (H @ base + q) + 0.5 * d @ H @ d
        assert model_change == pytest.approx(expected, rel=1e-7, abs=1e-7)
    np.testing.assert_allclose(qp.H[:n, :n], H)
    assert np.linalg.eigvalsh(H).min() > 0  # strictly convex


def _solve(qp):
    solver = make_qp_solver("daqp")
    solver.setup(qp.H, qp.q, qp.lb, qp.ub, qp.A, qp.l, qp.u)
    result = solver.solve()
    assert result.ok
    return result.x[:-1]


def test_free_electricity_moves_the_load_to_the_isg_up_to_its_limit(plant):
    """λ = 0, no SoC terms and moves nearly free: charge costs nothing, so over a 25 s horizon
    (the SoC stays far from its limits) the plan takes the ICE down to the lower edge of its
    window at every step (eq. 4.25: the ISG takes what its torque and current limits allow)."""
    params = dataclasses.replace(
        ECONOMIC, charge_value_g=0.0, terminal_weight_g=0.0, soc_weight_g=0.0, horizon_s=25.0,
        move_weight_g=1e-9,
    )  # fmt: skip
    _ctx, _lin, _z, qp = _problem(plant, params, load_W=150e3)
    du = _solve(qp)
    n = params.n_c
    moved = np.cumsum(du)  # u − u(k−1)
    np.testing.assert_allclose(moved, qp.l[:n], atol=1.0)  # the window's lower edge
    assert np.all(qp.l[:n] > -400.0 + 1.0)  # which is the ISG's limit, not zero ICE torque
    soc = qp.f + qp.Phi_u @ du
    assert soc.min() > plant.config.battery.soc_min  # not held back by the SoC limit
    assert np.all(moved < -100.0)  # the engine handed torque over


def test_terminal_weight_holds_soc_and_the_plan_charges_more_the_more_charge_is_worth(plant):
    ends = []
    for lam in (600.0, 1175.0, 2000.0):
        params = dataclasses.replace(ECONOMIC, charge_value_g=lam, terminal_weight_g=5.0)
        _ctx, _lin, _z, qp = _problem(plant, params)
        ends.append(float(qp.f[-1] + qp.Phi_u[-1] @ _solve(qp)))
    assert ends[0] <= ends[1] <= ends[2]
    held = dataclasses.replace(ECONOMIC, charge_value_g=2000.0, terminal_weight_g=1e4)
    _ctx, _lin, _z, qp = _problem(plant, held, soc=0.45)
    end = float(qp.f[-1] + qp.Phi_u[-1] @ _solve(qp))
    assert end == pytest.approx(held.soc_target, abs=5e-4)


@pytest.mark.parametrize(
    ("field", "value"),
    [("cost", "cheapest"), ("charge_value_g", -1.0), ("terminal_weight_g", float("nan")),
     ("soc_weight_g", -0.1), ("move_weight_g", 0.0), ("charge_fit_fraction", 1.5),
     ("ool_fuel_tolerance", -0.1)],
)  # fmt: skip
def test_bad_tuning_is_refused_naming_the_parameter(field, value):
    with pytest.raises(ValueError, match=rf"master\.{field}"):
        MasterMpcParameters(**{field: value})


def test_machine_file_keys_choose_the_cost():
    controller = ControllerParameters(master_cost="economic", master_charge_value_g=900.0)
    config = PowertrainConfig(controller=controller)
    params = MasterMpcParameters.from_config(config)
    assert params.cost == "economic" and params.charge_value_g == 900.0
    assert params.line_fuel_tolerance == 0.005
    assert MasterMpcParameters(cost="tracking").line_fuel_tolerance == 0.02
    tracking = ControllerParameters(master_cost="tracking")
    assert MasterMpcParameters.from_config(PowertrainConfig(controller=tracking)).cost == "tracking"
    with pytest.raises(ValueError, match=r"controller\.master_cost"):
        ControllerParameters(master_cost="cheap")


@pytest.mark.slow
def test_economic_master_in_closed_loop_holds_charge_and_cycles_less_energy(plant):
    """On a generated y cycle the economic master runs without stall or fallback, keeps the
    charge (|ΔSoC| < 1 %) and sends a smaller share of the energy through the ISG than the
    tracking master on the same cycle."""
    from nrmm.control import make_strategy
    from nrmm.cycles import generate_cycle
    from nrmm.simulation import simulate

    cycle = generate_cycle("y", 40.0, seed=7)
    out = {}
    for cost in ("tracking", "economic"):
        strategy = make_strategy("hybrid-mpc", forecaster="persistence", cost=cost)
        out[cost] = simulate(cycle, strategy, plant).summary
    econ = out["economic"]
    assert not econ["stalled"] and econ["master_fallback_count"] == 0
    assert abs(econ["total_delta_soc"]) < 0.01
    assert econ["eec_share"] < out["tracking"]["eec_share"]
