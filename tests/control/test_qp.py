"""QP adapter: every installed backend against analytic solutions, statuses, bad input."""

import numpy as np
import pytest

from nrmm.control.mpc.qp import QP_BACKENDS, available_backends, make_qp_solver

BACKENDS = [b for b in QP_BACKENDS if b in available_backends()]
TOL = {"daqp": 1e-8, "quadprog": 1e-8, "osqp": 1e-4, "proxsuite": 1e-5}


def _box_problem():
    """min ½ Σ h_i x_i² + q_i x_i, lb <= x <= ub: x* = clip(-q/h, lb, ub) (separable)."""
    h = np.array([2.0, 1.0, 4.0, 0.5])
    q = np.array([-4.0, 3.0, 1.0, -0.2])
    lb = np.array([-1.0, -1.0, -np.inf, 0.0])
    ub = np.array([1.0, np.inf, 0.1, 10.0])
    return np.diag(h), q, lb, ub, np.clip(-q / h, lb, ub)


def test_daqp_is_installed():
    assert "daqp" in BACKENDS


def test_update_takes_every_new_value_of_a_reused_array():
    """A writable array changed in place after an update is read again; a read-only one given
    again need not be (it cannot have changed), and a different one replaces it."""
    H, q, lb, ub, _ = _box_problem()
    A = np.array([[1.0, 1.0, 0.0, 0.0]])
    s = make_qp_solver("daqp")
    s.setup(H, q, lb, ub, A, np.array([-np.inf]), np.array([np.inf]))
    q_buffer = q.copy()
    s.update(q=q_buffer)
    q_buffer *= -1.0  # the same array, new values
    s.update(q=q_buffer)
    np.testing.assert_allclose(s.solve().x, np.clip(q / np.diag(H), lb, ub), atol=1e-8)
    fixed = np.array([-0.5, -0.5, -0.5, -0.5])
    fixed.flags.writeable = False
    s.update(lb=fixed)
    s.update(lb=fixed)
    np.testing.assert_allclose(s.solve().x, np.clip(q / np.diag(H), fixed, ub), atol=1e-8)
    s.update(lb=lb)
    np.testing.assert_allclose(s.solve().x, np.clip(q / np.diag(H), lb, ub), atol=1e-8)


@pytest.mark.parametrize("backend", BACKENDS)
def test_box_qp_matches_the_clipped_unconstrained_minimum(backend):
    H, q, lb, ub, expected = _box_problem()
    A = np.array([[1.0, 1.0, 0.0, 0.0]])
    s = make_qp_solver(backend)
    s.setup(H, q, lb, ub, A, np.array([-np.inf]), np.array([np.inf]))
    r = s.solve()
    assert r.ok
    np.testing.assert_allclose(r.x, expected, atol=TOL[backend])
    # update q only; the new optimum is again analytic
    s.update(q=-q)
    r = s.solve()
    np.testing.assert_allclose(r.x, np.clip(q / np.diag(H), lb, ub), atol=TOL[backend])


@pytest.mark.parametrize("backend", BACKENDS)
def test_general_constraint_active_matches_kkt(backend):
    # min ½|x|² - [1, 1]ᵀx s.t. x1 + x2 <= 1  ->  x = [0.5, 0.5]
    s = make_qp_solver(backend)
    inf = np.full(2, np.inf)
    s.setup(
        np.eye(2), -np.ones(2), -inf, inf, np.ones((1, 2)), np.array([-np.inf]), np.array([1.0])
    )
    r = s.solve()
    np.testing.assert_allclose(r.x, [0.5, 0.5], atol=TOL[backend])


@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_is_a_status_not_an_exception(backend):
    s = make_qp_solver(backend)
    inf = np.full(2, np.inf)
    A = np.array([[1.0, 0.0], [1.0, 0.0]])
    s.setup(
        np.eye(2), np.zeros(2), -inf, inf, A, np.array([1.0, -np.inf]), np.array([np.inf, -1.0])
    )
    r = s.solve()
    assert not r.ok
    assert r.status in ("infeasible", "iteration_limit") or r.status.startswith("failed")
    assert np.all(np.isnan(r.x))


def test_bad_input_names_expected_and_got():
    with pytest.raises(ValueError, match="backend: expected one of"):
        make_qp_solver("cvx")
    s = make_qp_solver("daqp")
    inf = np.full(2, np.inf)
    with pytest.raises(ValueError, match=r"H: expected a symmetric square matrix"):
        s.setup(np.array([[1.0, 2.0], [0.0, 1.0]]), np.zeros(2), -inf, inf, np.eye(2), -inf, inf)
    s.setup(np.eye(2), np.zeros(2), -inf, inf, np.eye(2), -inf, inf)
    with pytest.raises(ValueError, match=r"q: expected shape \(2,\), got \(3,\)"):
        s.update(q=np.zeros(3))
    with pytest.raises(ValueError, match=r"l/u\[0\]: expected ordered"):
        s.update(l=np.array([1.0, 0.0]), u=np.array([0.0, 1.0]))
    with pytest.raises(ValueError, match="expected setup"):
        make_qp_solver("daqp").solve()


def _random_qp(rng, n=12, m=6, slack=True):
    """A strictly convex QP; with ``slack`` its last variable is decoupled in H (a soft
    constraint's slack: linear cost > 0, bound at 0, a ±1 column in the rows)."""
    M = rng.standard_normal((n, n))
    H = M @ M.T + n * np.eye(n)
    q = rng.standard_normal(n) * rng.choice([0.1, 1.0, 10.0])
    lb, ub = -rng.uniform(0.05, 2.0, n), rng.uniform(0.05, 2.0, n)
    A = rng.standard_normal((m, n))
    center = A @ np.clip(np.linalg.solve(H, -q), lb, ub)
    width = rng.uniform(0.01, 3.0, m)
    l, u = center - width, center + width  # noqa: E741
    if slack:
        H[-1, :], H[:, -1] = 0.0, 0.0
        H[-1, -1] = 2.0
        q[-1], lb[-1], ub[-1] = 5.0, 0.0, np.inf
    return H, q, lb, ub, A, l, u


@pytest.mark.parametrize("slack", [True, False])
def test_free_first_gives_the_backends_optimum_and_answers_only_unconstrained_cases(slack):
    """``free_first`` changes the cost of a solve, never its result: against DAQP alone on
    random problems, some with active bounds or rows (then the backend answers: iterations >
    0), some without (answered by the free minimiser: 0 iterations)."""
    rng = np.random.default_rng(7)
    answered_free = answered_by_backend = 0
    for trial in range(60):
        problem = _random_qp(rng, slack=slack)
        perm = rng.permutation(problem[0].shape[0]) if trial % 2 else None
        if perm is not None:  # the decoupled variable anywhere, not only last
            H, q, lb, ub, A, l, u = problem  # noqa: E741
            problem = (H[np.ix_(perm, perm)], q[perm], lb[perm], ub[perm], A[:, perm], l, u)
        plain, free = make_qp_solver("daqp"), make_qp_solver("daqp", free_first=True)
        plain.setup(*problem)
        free.setup(*problem)
        expected, got = plain.solve(), free.solve()
        assert expected.ok and got.ok
        np.testing.assert_allclose(got.x, expected.x, atol=1e-8)
        if got.iterations == 0:
            answered_free += 1
            H, q = problem[0], problem[1]
            free_vars = np.diagonal(H) != 2.0 if slack else np.ones(q.size, bool)
            gradient = H @ got.x + q  # zero where nothing is active
            np.testing.assert_allclose(gradient[free_vars], 0.0, atol=1e-8)
        else:
            answered_by_backend += 1
        free.update(q=problem[1] * 1.5)  # after a set-up by either path, updates still hold
        plain.update(q=problem[1] * 1.5)
        np.testing.assert_allclose(free.solve().x, plain.solve().x, atol=1e-8)
    assert answered_free >= 5 and answered_by_backend >= 5
