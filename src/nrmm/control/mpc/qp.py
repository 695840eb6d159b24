"""The QP solver adapter: one setup/update/solve lifecycle over several QP libraries.

The slave MPC solves, every 10 ms, a dense strictly convex QP of fixed structure

.. math::
    \\min_x \\tfrac12 x^T H x + q^T x \\quad\\text{s.t.}\\quad
    lb \\le x \\le ub, \\qquad l \\le A x \\le u

in which ``H`` and ``A`` never change and only ``q, lb, ub, l, u`` do. Following OSQP's
lifecycle (docs/contributing.md), :meth:`QpSolver.setup` factorises once and :meth:`QpSolver.update`
replaces vectors; :meth:`QpSolver.solve` warm-starts from the previous solution where the
backend can. A failed solve is a status (:class:`QpResult`), never an exception.

Backends (imported when a solver is created, so ``import nrmm.control`` stays light):

* ``"daqp"``: DAQP dual active-set (Arnström, Bemporad, Axehill 2022), workspace reused across
  solves, warm start from the previous active set (the default);
* ``"quadprog"``: Goldfarb-Idnani dual active-set with the Cholesky factor of ``H`` computed
  once (no warm start in that library);
* ``"osqp"``: OSQP ADMM (Stellato et al. 2020), warm-started primal and dual, polished;
* ``"proxsuite"``: ProxQP dense (Bambade et al. 2022), warm-started with the previous result.

With ``free_first`` (the master MPC sets a new problem up at every step), :meth:`QpSolver.solve`
first tries the problem's **free minimiser** before the backend is set up: every variable
unconstrained, except that a variable decoupled from the others in ``H`` (a zero off-diagonal
row, such as a soft constraint's slack) takes its one-dimensional minimum clipped to its bounds.
If that point meets every bound and row it is the optimum (the KKT conditions hold with no
active row and the clipped decoupled variables' bound multipliers of the right sign), and it
costs one Cholesky solve (LAPACK ``dposv``) instead of the backend's set-up; otherwise the
backend solves as usual. Written here because it is only the trivial case of an active-set
method: no QP library offers "try the unconstrained point before factorising for constraints".

Infinite bounds are ``±inf``. Statuses: ``"solved"``, ``"infeasible"``, ``"iteration_limit"``,
``"failed"``.

References
----------
D. Arnström, A. Bemporad, D. Axehill, "A dual active-set solver for embedded quadratic
programming using recursive LDLᵀ updates", IEEE TAC 67(8), 2022.
"""

from __future__ import annotations

import importlib
import math
import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numba import njit
from scipy.linalg.lapack import dposv

__all__ = ["QP_BACKENDS", "QpResult", "QpSolver", "available_backends", "make_qp_solver"]

QP_BACKENDS = ("daqp", "quadprog", "osqp", "proxsuite")
_MODULES = {"daqp": "daqp", "quadprog": "quadprog", "osqp": "osqp", "proxsuite": "proxsuite"}
_DAQP_STATUS = {1: "solved", 2: "solved", -1: "infeasible", -4: "iteration_limit"}
_BIG = 1e20  # finite stand-in for an infinite bound where a backend needs one


class QpResult(NamedTuple):
    """Outcome of one solve: ``x`` is NaN-filled unless ``status == "solved"``."""

    x: np.ndarray
    status: str
    iterations: int = 0
    solve_time_s: float = 0.0

    @property
    def ok(self) -> bool:
        """True when the solve produced an optimal ``x``."""
        return self.status == "solved"


def available_backends() -> tuple[str, ...]:
    """The backends whose Python package is installed."""
    found = []
    for name in QP_BACKENDS:
        try:
            importlib.import_module(_MODULES[name])
        except ImportError:
            continue
        found.append(name)
    return tuple(found)


# Compiled checks of the vectors of a solve: the same comparisons as numpy's
# ``(lower <= upper).all()`` and ``np.isfinite(q).all()``, without the call overhead of each
# ufunc and reduction (microseconds at the slave's 10 ms rate).
@njit(cache=True)
def _ordered_and_finite(lower: np.ndarray, upper: np.ndarray, q: np.ndarray) -> bool:
    """``lower <= upper`` everywhere (False on NaN) and ``q`` finite."""
    for i in range(lower.shape[0]):
        if not lower[i] <= upper[i]:
            return False
    return _all_finite(q)


@njit(cache=True)
def _all_finite(x: np.ndarray) -> bool:
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True


def _vec(name: str, value: Any, n: int) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {v.shape}")
    if np.any(np.isnan(v)):
        raise ValueError(f"{name}: expected numbers or ±inf, got NaN")
    return v


@dataclass
class QpSolver:
    """A dense QP of fixed structure behind the setup/update/solve lifecycle.

    Parameters
    ----------
    backend : str
        One of :data:`QP_BACKENDS`.
    settings : dict
        Backend settings passed through (e.g. ``{"iter_limit": 200}`` for DAQP).
    free_first : bool
        Try the free minimiser of each new problem before setting the backend up (module
        docstring); a solve it answers reports 0 iterations.
    """

    backend: str = "daqp"
    settings: dict[str, Any] = field(default_factory=dict)
    free_first: bool = False

    def __post_init__(self) -> None:
        if self.backend not in QP_BACKENDS:
            raise ValueError(f"backend: expected one of {list(QP_BACKENDS)}, got {self.backend!r}")
        try:
            self._lib = importlib.import_module(_MODULES[self.backend])
        except ImportError as exc:
            raise ValueError(
                f"backend {self.backend!r}: the Python package {_MODULES[self.backend]!r} is not "
                f"installed (pip install {_MODULES[self.backend]}); installed: "
                f"{list(available_backends())}"
            ) from exc
        self._ready = False

    # -- lifecycle ---------------------------------------------------------------------------
    def setup(
        self,
        H: np.ndarray,
        q: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        A: np.ndarray,
        l: np.ndarray,  # noqa: E741 (OSQP's name)
        u: np.ndarray,
    ) -> None:
        """Fix ``H`` and ``A`` (factorised once) and set the first vectors."""
        H = np.asarray(H, float)
        n = H.shape[0]
        if H.shape != (n, n) or not (
            np.array_equal(H, H.T)  # the usual case, one pass; else within rounding:
            or np.abs(H - H.T).max() <= 1e-9 * max(1.0, np.abs(H).max())
        ):  # symmetric; NaN fails both comparisons
            raise ValueError(f"H: expected a symmetric square matrix, got shape {H.shape}")
        A = np.asarray(A, float)
        if A.ndim != 2 or A.shape[1] != n:
            raise ValueError(f"A: expected shape (m, {n}), got {A.shape}")
        self.n_, self.m_ = n, A.shape[0]
        self.H_, self.A_ = H, A
        # lower/upper bounds of [x; A x] in one buffer each; lb_, l_ (ub_, u_) are views
        self.lower_ = np.empty(n + self.m_)
        self.upper_ = np.empty(n + self.m_)
        self.lb_, self.l_ = self.lower_[:n], self.lower_[n:]
        self.ub_, self.u_ = self.upper_[:n], self.upper_[n:]
        self.q_ = _vec("q", q, n).copy()
        self.lb_[:], self.ub_[:] = _vec("lb", lb, n), _vec("ub", ub, n)
        self.l_[:], self.u_[:] = _vec("l", l, self.m_), _vec("u", u, self.m_)
        self._check()
        self._backend_ready = False
        if not self.free_first:
            self._setup_backend()
        # the read-only vectors given last, by name (None: copy the next one)
        self._last: dict[str, np.ndarray | None] = dict.fromkeys(("lb", "ub", "l", "u", "q"))
        self._targets = {"lb": self.lb_, "ub": self.ub_, "l": self.l_, "u": self.u_, "q": self.q_}
        self._ready = True
        self.x_prev_: np.ndarray | None = None

    def update(
        self,
        q: np.ndarray | None = None,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
        l: np.ndarray | None = None,  # noqa: E741
        u: np.ndarray | None = None,
    ) -> None:
        """Replace the given vectors (the structure stays)."""
        if not self._ready:
            raise ValueError("update: expected setup() first, got no problem")
        last, targets = self._last, self._targets
        for name, value in (("lb", lb), ("ub", ub), ("l", l), ("u", u), ("q", q)):
            if value is None or value is last[name]:
                continue
            target = targets[name]
            shape = value.shape if isinstance(value, np.ndarray) else np.shape(value)
            if shape != target.shape:
                raise ValueError(f"{name}: expected shape {target.shape}, got {shape}")
            target[:] = value
            # a read-only array that owns its data cannot change: given again, not copied again
            fixed = isinstance(value, np.ndarray) and value.base is None
            last[name] = value if fixed and not value.flags.writeable else None
        self._check()

    def _check(self) -> None:
        """Bounds ordered (this also rejects NaN), q finite."""
        if _ordered_and_finite(self.lower_, self.upper_, self.q_):  # the usual case, at once
            return
        if not (self.lower_ <= self.upper_).all():
            bad = np.flatnonzero(~(self.lower_ <= self.upper_))
            i = int(bad[0])
            kind, j = ("lb/ub", i) if i < self.n_ else ("l/u", i - self.n_)
            raise ValueError(
                f"{kind}[{j}]: expected ordered, non-NaN bounds, got lower={self.lower_[i]!r}, "
                f"upper={self.upper_[i]!r} ({bad.size} rows)"
            )
        if not np.isfinite(self.q_).all():
            raise ValueError("q: expected finite numbers, got NaN or inf")

    def solve(self) -> QpResult:
        """Solve the current problem; failures come back as a status."""
        if not self._ready:
            raise ValueError("solve: expected setup() first, got no problem")
        start = time.perf_counter()
        if not self._backend_ready:
            free = self._free_minimiser()
            if free is not None:
                self.x_prev_ = free
                return QpResult(free, "solved", 0, time.perf_counter() - start)
            self._setup_backend()
        try:
            x, status, iterations = self._solve_backend()
        except (ValueError, ArithmeticError, RuntimeError) as exc:  # library errors -> status
            x, status, iterations = None, f"failed ({type(exc).__name__}: {exc})", 0
        elapsed = time.perf_counter() - start
        if status != "solved" or x is None or not _all_finite(np.asarray(x, float)):
            status = status if status != "solved" else "failed (non-finite solution)"
            return QpResult(np.full(self.n_, np.nan), status, iterations, elapsed)
        self.x_prev_ = x
        return QpResult(np.asarray(x, float), "solved", iterations, elapsed)

    def _setup_backend(self) -> None:
        getattr(self, f"_setup_{self.backend}")()
        self._solve_backend = getattr(self, f"_solve_{self.backend}")
        self._backend_ready = True

    def _free_minimiser(self) -> np.ndarray | None:
        """The free minimiser of the current problem (module docstring), or None when it
        violates a bound or a row, or the coupled block of ``H`` is not positive definite."""
        H, q, lb, ub = self.H_, self.q_, self.lb_, self.ub_
        diag = np.diagonal(H)
        decoupled = (np.count_nonzero(H, axis=1) == 1) & (diag > 0.0)
        x = np.empty(self.n_)
        x[decoupled] = np.minimum(np.maximum(-q[decoupled] / diag[decoupled], lb[decoupled]),
                                  ub[decoupled])  # fmt: skip
        coupled = ~decoupled
        k = int(np.count_nonzero(coupled))
        if k:
            prefix = bool(coupled[:k].all())  # the usual layout: the decoupled ones last
            block = H[:k, :k] if prefix else H[np.ix_(coupled, coupled)]
            _, x_c, info = dposv(block.T, -q[coupled])  # H symmetric: its transpose is F-order
            if info != 0:
                return None
            x[coupled] = x_c
        if not ((x >= lb).all() and (x <= ub).all()):  # NaN fails too
            return None
        if self.m_:
            rows = self.A_ @ x
            if not ((rows >= self.l_).all() and (rows <= self.u_).all()):
                return None
        return x

    # -- DAQP ----------------------------------------------------------------------------------
    def _setup_daqp(self) -> None:
        self._model = self._lib.Model()
        flag, _ = self._model.setup(
            self.H_, self.q_, self.A_, self._daqp_upper(), self._daqp_lower()
        )
        if flag < 0:
            raise ValueError(f"daqp setup: expected a positive definite H, got exit flag {flag}")
        if self.settings:
            self._model.settings = dict(self.settings)

    def _daqp_upper(self) -> np.ndarray:
        return self.upper_  # DAQP takes ±inf

    def _daqp_lower(self) -> np.ndarray:
        return self.lower_

    def _solve_daqp(self) -> tuple[np.ndarray, str, int]:
        self._model.update(f=self.q_, bupper=self._daqp_upper(), blower=self._daqp_lower())
        x, _fval, flag, info = self._model.solve()  # warm start: the last active set is kept
        status = _DAQP_STATUS.get(int(flag)) or f"failed (daqp exit flag {flag})"
        return x, status, int(info["iterations"])

    # -- quadprog ------------------------------------------------------------------------------
    def _setup_quadprog(self) -> None:
        L = np.linalg.cholesky(self.H_)  # H = L Lᵀ = Rᵀ R with R = Lᵀ
        self._r_inv = np.linalg.inv(L.T)  # quadprog's factorized=True takes R⁻¹
        eye = np.eye(self.n_)
        self._c_all = np.vstack([eye, -eye, self.A_, -self.A_])

    def _solve_quadprog(self) -> tuple[np.ndarray, str, int]:
        b = np.concatenate([self.lb_, -self.ub_, self.l_, -self.u_])
        keep = np.isfinite(b) & (np.abs(b) < _BIG)
        try:
            out = self._lib.solve_qp(
                self._r_inv, -self.q_, self._c_all[keep].T, b[keep], 0, factorized=True
            )
        except ValueError as exc:
            if "constraints are inconsistent" in str(exc):
                return np.full(self.n_, np.nan), "infeasible", 0
            raise
        return out[0], "solved", int(out[3][0])

    # -- OSQP ----------------------------------------------------------------------------------
    def _osqp_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.lower_, self.upper_  # OSQP maps ±inf to its own infinity

    def _setup_osqp(self) -> None:
        from scipy import sparse

        settings = {
            "verbose": False,
            "warm_starting": True,
            "polishing": True,
            "eps_abs": 1e-5,
            "eps_rel": 1e-5,
            "max_iter": 10000,
        }
        settings.update(self.settings)
        lo, hi = self._osqp_bounds()
        self._osqp = self._lib.OSQP()
        self._osqp.setup(
            sparse.csc_matrix(np.triu(self.H_)),
            self.q_,
            sparse.csc_matrix(np.vstack([np.eye(self.n_), self.A_])),
            lo,
            hi,
            **settings,
        )

    def _solve_osqp(self) -> tuple[np.ndarray, str, int]:
        lo, hi = self._osqp_bounds()
        self._osqp.update(q=self.q_, l=lo, u=hi)
        res = self._osqp.solve(raise_error=False)
        name = str(res.info.status).lower()
        if name.startswith("solved") and "inaccurate" not in name:
            status = "solved"
        elif "infeasible" in name:
            status = "infeasible"
        elif "maximum iterations" in name or "max_iter" in name:
            status = "iteration_limit"
        else:
            status = f"failed (osqp: {res.info.status})"
        return res.x, status, int(res.info.iter)

    # -- ProxSuite -----------------------------------------------------------------------------
    def _setup_proxsuite(self) -> None:
        proxqp = self._lib.proxqp
        self._prox = proxqp.dense.QP(self.n_, 0, self.m_, True)
        self._prox.settings.eps_abs = float(self.settings.get("eps_abs", 1e-7))
        self._prox.settings.verbose = False
        # warm start only once a previous result exists (ProxSuite 0.8 crashes otherwise)
        self._prox_warm = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._prox_solved = proxqp.QPSolverOutput.PROXQP_SOLVED
        self._prox_infeasible = proxqp.QPSolverOutput.PROXQP_PRIMAL_INFEASIBLE
        self._prox_maxiter = proxqp.QPSolverOutput.PROXQP_MAX_ITER_REACHED
        # ProxSuite may keep pointers to the arrays it was given: keep them alive here
        self._prox_keep = (np.zeros((0, self.n_)), np.zeros(0), *self._prox_vectors())
        self._prox.init(self.H_, self.q_, *self._prox_keep[:2], self.A_, *self._prox_keep[2:])

    def _prox_vectors(self) -> tuple[np.ndarray, ...]:
        c = lambda v: np.clip(v, -_BIG, _BIG)  # noqa: E731
        return c(self.l_), c(self.u_), c(self.lb_), c(self.ub_)

    def _solve_proxsuite(self) -> tuple[np.ndarray, str, int]:
        l, u, lb, ub = self._prox_vectors()  # noqa: E741
        self._prox_keep = (*self._prox_keep[:2], l, u, lb, ub)
        self._prox.update(g=self.q_, l=l, u=u, l_box=lb, u_box=ub, update_preconditioner=False)
        self._prox.solve()
        self._prox.settings.initial_guess = self._prox_warm
        info = self._prox.results.info
        if info.status == self._prox_solved:
            status = "solved"
        elif info.status == self._prox_infeasible:
            status = "infeasible"
        elif info.status == self._prox_maxiter:
            status = "iteration_limit"
        else:
            status = f"failed (proxsuite: {info.status})"
        return np.array(self._prox.results.x), status, int(info.iter)


def make_qp_solver(backend: str = "daqp", free_first: bool = False, **settings: Any) -> QpSolver:
    """A :class:`QpSolver` for ``backend`` with backend ``settings`` (``free_first``: see
    :class:`QpSolver`)."""
    return QpSolver(backend, dict(settings), free_first)
