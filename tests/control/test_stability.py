"""Terminal set (Gilbert and Tan) and N-step admissible set of the slave (section 4.3.4)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrmm.control.mpc.slave import SlaveMpc
from nrmm.control.mpc.slave_model import dare_terminal_weight
from nrmm.control.mpc.stability import maximal_admissible_set, slave_admissible_sets


def _box(n):
    """|x_i| <= 1 as H x <= h."""
    return np.vstack([np.eye(n), -np.eye(n)]), np.ones(2 * n)


def test_a_contraction_inside_a_box_keeps_the_box():
    H, h = _box(2)
    terminal, k_star = maximal_admissible_set(np.diag([0.5, -0.8]), H, h)
    assert k_star == 0  # a diagonal contraction never leaves the box: the box itself
    assert terminal.contains(np.array([0.99, -0.99]))
    assert not terminal.contains(np.array([1.01, 0.0]))


def test_a_rotation_cuts_the_box_to_the_states_that_stay_inside():
    H, h = _box(2)
    theta = np.pi / 4
    rotation = 0.95 * np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    terminal, k_star = maximal_admissible_set(rotation, H, h)
    assert k_star >= 1
    corner = np.array([0.99, 0.99])  # in the box, but rotated by 45° it leaves it
    assert not terminal.contains(corner)
    assert np.linalg.norm(rotation @ corner, np.inf) > 1.0


@pytest.mark.slow
@given(seed=st.integers(0, 10_000))
@settings(max_examples=15, deadline=None)
def test_the_set_is_invariant_and_maximal(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3))
    A *= 0.9 / np.max(np.abs(np.linalg.eigvals(A)))  # asymptotically stable, not normal
    box, _ = np.linalg.qr(rng.normal(size=(3, 3)))  # a rotated box and two more cuts: bounded
    H = np.vstack([box, -box, rng.normal(size=(2, 3))])
    h = rng.uniform(0.5, 2.0, 8)
    terminal, k_star = maximal_admissible_set(A, H, h)
    points = rng.uniform(-3.0, 3.0, (400, 3))
    for x in points:
        trajectory = [np.linalg.matrix_power(A, k) @ x for k in range(k_star + 60)]
        admissible = all(np.all(H @ z <= h + 1e-9) for z in trajectory)
        assert terminal.contains(x, tol=1e-7) == admissible or np.any(
            np.abs(terminal.H @ x - terminal.h) < 1e-6  # on the boundary: either answer
        )


def test_bad_systems_are_refused():
    H, h = _box(1)
    with pytest.raises(ValueError, match="not asymptotically stable"):
        maximal_admissible_set(np.array([[1.0]]), H, h)
    with pytest.raises(ValueError, match="origin strictly inside"):
        maximal_admissible_set(np.array([[0.5]]), H, np.array([1.0, 0.0]))


@pytest.fixture(scope="module")
def slave_sets():
    slave = SlaveMpc()
    m, p = slave.problem.model, slave.params
    _, K = dare_terminal_weight(m.A_s, m.B_s, m.C_s, p.q_s, np.diag(p.r_s))
    c, dt = p.constraints, m.dt_s
    return slave_admissible_sets(
        m.A_s, m.B_s, K,
        ((c.ice_rate_min_Nm_s * dt, -c.isg_rate_max_Nm_s * dt),
         (c.ice_rate_max_Nm_s * dt, c.isg_rate_max_Nm_s * dt)),
        ((-400.0, -750.0), (1000.0, 750.0)),  # set-points around 400 / 0 N·m
        (104.72, 209.44), 150.0, steps=25,
    )  # fmt: skip


def _z(d_speed=0.0, d_ice=0.0, d_isg=0.0, error=0.0, u_ice=0.0, u_isg=0.0):
    return np.array([d_speed, d_ice, d_isg, error, u_ice, u_isg])


def test_the_slave_terminal_set_is_invariant_under_its_terminal_law(slave_sets):
    s = slave_sets
    A_cl = s.A - s.B @ s.K
    rng = np.random.default_rng(3)
    candidates = rng.uniform([-1, -50, -200, -30, -300, -600], [1, 50, 200, 30, 900, 600],
                             (6000, 6))  # fmt: skip
    inside = candidates[s.terminal.contains(candidates)]
    assert len(inside) > 50
    moves = -inside @ s.K.T
    assert np.all((moves >= s.move_low - 1e-9) & (moves <= s.move_high + 1e-9))
    outputs = inside @ s.outputs.T
    assert np.all((outputs >= s.output_low - 1e-9) & (outputs <= s.output_high + 1e-9))
    assert np.all(s.terminal.contains(inside @ A_cl.T, tol=1e-7))


def test_the_terminal_set_lies_in_the_admissible_set_and_its_moves_reach_it(slave_sets):
    s = slave_sets
    for z in (_z(error=2.0), _z(0.2, 5.0, -20.0, -3.0, 50.0, -50.0)):
        assert s.terminal.contains(z)
        assert s.in_admissible_set(z)[0]
    z = _z(error=-20.0)  # well below the demand: outside X_f, inside X_25
    assert not s.terminal.contains(z)
    ok, moves = s.in_admissible_set(z)
    assert ok
    assert np.all((moves >= s.move_low - 1e-7) & (moves <= s.move_high + 1e-7))
    for du in moves:
        z = s.A @ z + s.B @ du
        out = s.outputs @ z
        assert np.all((out >= s.output_low - 1e-7) & (out <= s.output_high + 1e-7))
    assert s.terminal.contains(z, tol=1e-6)
    assert not s.in_admissible_set(_z(error=-50.0))[0]  # 4.7 rad/s below ω_min


def test_the_set_point_limits_bound_what_the_slave_can_recover(slave_sets):
    s = slave_sets
    # the same speed error with the ISG set-point already at its upper limit: less to give
    assert s.in_admissible_set(_z(error=-8.0))[0]
    assert not s.in_admissible_set(_z(error=-8.0, u_isg=749.0, u_ice=990.0))[0]
