"""Slave process model (eq. 4.8-4.10), incremental form (4.35) and prediction (4.40-4.43)."""

import numpy as np
import pytest

from nrmm.control.mpc.slave_model import (
    augment,
    dare_terminal_weight,
    prediction_matrices,
    slave_model,
)


@pytest.fixture(scope="module")
def model():
    return slave_model(0.01, 10.0, 0.1, 0.05)


def test_eq_4_10_entries_and_load_sign(model):
    assert model.A[0, 1] == model.A[0, 2] == pytest.approx(0.001)
    assert model.A[1, 1] == pytest.approx(0.1 / 0.11)
    assert model.B[2, 1] == pytest.approx(0.01 / 0.06)
    # eq. 4.4: a positive load torque decelerates the shaft (docs/conventions.md: eq. 4.10's slip)
    assert model.E[0, 0] == pytest.approx(-0.001)


def test_zoh_matches_the_plant_lag():
    m = slave_model(0.01, 10.0, 0.1, 0.05, lag="zoh")
    assert m.A[1, 1] == pytest.approx(np.exp(-0.1))
    assert m.A[2, 2] == pytest.approx(np.exp(-0.2))


def test_bad_input_names_expected_and_got():
    with pytest.raises(ValueError, match="tau_ice_s: expected a finite number > 0, got -1"):
        slave_model(0.01, 10.0, -1, 0.05)
    with pytest.raises(ValueError, match="lag: expected one of"):
        slave_model(0.01, 10.0, 0.1, 0.05, lag="euler")
    m = slave_model(0.01, 10.0, 0.1, 0.05)
    with pytest.raises(ValueError, match="n_c <= n_p"):
        prediction_matrices(m.A_s, m.B_s, m.C_s, m.E_s, 5, 6)


def _simulate_original(model, x0, u_prev, z_prev, du, dz):
    """Direct simulation of eq. 4.8 (the non-incremental model) from explicit inputs."""
    x = x0["x"]
    u, z = u_prev.copy(), z_prev
    xs = []
    for k in range(len(dz)):
        if k < len(du):
            u = u + du[k]
        z = z + dz[k]
        x = model.A @ x + model.B @ u + model.E[:, 0] * z
        xs.append(x)
    return np.array(xs)


@pytest.mark.parametrize(("n_p", "n_c"), [(25, 25), (10, 4), (2, 1)])
def test_prediction_matrices_equal_direct_simulation(model, n_p, n_c):
    rng = np.random.default_rng(3)
    F, Phi_u, Phi_z = prediction_matrices(model.A_s, model.B_s, model.C_s, model.E_s, n_p, n_c)
    assert F.shape == (n_p - 1 + 4, 4)
    assert Phi_u.shape == (n_p - 1 + 4, 2 * n_c)
    assert Phi_z.shape == (n_p - 1 + 4, n_p)
    # a consistent past: x(k-1), u(k-1), z(k-1) -> x(k)
    x_km1 = np.array([140.0, 600.0, -100.0])
    u_km1 = np.array([650.0, -50.0])
    z_km1 = 450.0
    x_k = model.A @ x_km1 + model.B @ u_km1 + model.E[:, 0] * z_km1
    du = rng.normal(0, 20, (n_c, 2))
    dz = rng.normal(0, 30, n_p)
    direct = _simulate_original(model, {"x_prev": x_km1, "x": x_k}, u_km1, z_km1, du, dz)
    x_s = np.concatenate([x_k - x_km1, [x_k[0]]])
    y = F @ x_s + Phi_u @ du.ravel() + Phi_z @ dz
    np.testing.assert_allclose(y[: n_p - 1], direct[: n_p - 1, 0], rtol=0, atol=1e-9)
    terminal = np.concatenate([direct[n_p - 1] - direct[n_p - 2], [direct[n_p - 1, 0]]])
    np.testing.assert_allclose(y[n_p - 1 :], terminal, rtol=0, atol=1e-9)


def _dare_by_iteration(A, B, Q, R, n=20000):
    """Independent DARE solution: value iteration of the Riccati recursion to a fixed point."""
    P = Q.copy()
    for _ in range(n):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P_next = A.T @ P @ A - A.T @ P @ B @ K + Q
        if np.max(np.abs(P_next - P)) < 1e-10 * max(1.0, np.max(np.abs(P))):
            return P_next
        P = P_next
    raise AssertionError("value iteration did not converge")


def test_dare_terminal_weight_against_value_iteration(model):
    R = np.diag([10.0, 2.0])
    P, K = dare_terminal_weight(model.A_s, model.B_s, model.C_s, 100.0, R)
    P_ref = _dare_by_iteration(model.A_s, model.B_s, model.C_s.T @ (100.0 * model.C_s), R)
    np.testing.assert_allclose(P, P_ref, rtol=1e-6)
    # closed loop stable
    assert np.max(np.abs(np.linalg.eigvals(model.A_s - model.B_s @ K))) < 1.0


def test_augment_checks_shapes():
    with pytest.raises(ValueError, match="augment: expected"):
        augment(np.eye(3), np.zeros((3, 2)), np.zeros((1, 2)), np.zeros((3, 1)))
