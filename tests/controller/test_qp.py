"""controller.qp.DenseQP on its own: solutions and duals of small QPs with known answers, the
failure statuses, the cold-start retry, the per-row tolerance, and the direct OSQP calls against
osqp's public wrapper (the same numbers, bit for bit, along a warm-started sequence)."""

from __future__ import annotations

import numpy as np
import osqp
import pytest
from scipy import sparse

from controller.qp import RHO0, DenseQP


def box_qp(n: int, lo: float, hi: float):
    """min ½|x − c|² (H = 1, g = −c) over lo <= x <= hi: x* = clip(c, lo, hi)."""
    c = np.linspace(-2.0, 2.0, n)
    return np.eye(n), -c, np.eye(n), np.full(n, lo), np.full(n, hi), c


def test_box_qp_solution_and_dual_signs():
    H, g, C, l, u, c = box_qp(6, -1.0, 1.0)
    res = DenseQP(6, np.eye(6, dtype=bool), 1e-9, 10000).solve(H, g, C, l, u)
    assert res.ok and res.status == "solved" and not res.retried
    np.testing.assert_allclose(res.x, np.clip(c, -1.0, 1.0), atol=1e-7)
    # y_i < 0 at an active lower bound, > 0 at an active upper bound, 0 inside
    assert np.all(res.y[c < -1.0] < 0) and np.all(res.y[c > 1.0] > 0)
    np.testing.assert_allclose(res.y[np.abs(c) < 1.0], 0.0, atol=1e-7)
    assert res.rho is not None and res.rho > 0 and res.iterations > 0


def test_equality_rows_and_scaled_variables():
    """A badly scaled Hessian (the Jacobi pre-conditioning's case) and an equality row."""
    H = np.diag([1e-4, 1.0, 1e4])
    g = np.array([-1e-4, -2.0, 3e4])
    C = np.vstack([np.eye(3), [[1.0, 1.0, 1.0]]])
    l = np.array([-10.0, -10.0, -10.0, 0.5])
    u = np.array([10.0, 10.0, 10.0, 0.5])
    mask = np.vstack([np.eye(3, dtype=bool), np.ones((1, 3), dtype=bool)])
    res = DenseQP(3, mask, 1e-10, 20000).solve(H, g, C, l, u)
    assert res.ok
    # KKT of min ½xᵀHx + gᵀx s.t. 1ᵀx = 0.5 (box inactive): Hx + g + λ1 = 0
    K = np.block([[H, np.ones((3, 1))], [np.ones((1, 3)), np.zeros((1, 1))]])
    x_ref = np.linalg.solve(K, np.concatenate([-g, [0.5]]))[:3]
    np.testing.assert_allclose(res.x, x_ref, rtol=1e-5, atol=1e-6)
    assert abs(res.x.sum() - 0.5) <= res.row_tol[3]


def test_row_tolerance_bounds_the_constraint_violation():
    H, g, C, l, u, _ = box_qp(8, -0.5, 0.5)
    res = DenseQP(8, np.eye(8, dtype=bool), 1e-4, 10000).solve(H, g, C, l, u)  # loose: visible violations
    assert res.ok and res.row_tol.shape == (8,) and np.all(res.row_tol > 0)
    Cx = C @ res.x
    assert np.all(Cx >= l - res.row_tol) and np.all(Cx <= u + res.row_tol)


@pytest.mark.parametrize("bad, status", [
    ({"g": np.array([np.nan, 0.0])}, "non-finite QP data"),
    ({"H": np.array([[np.inf, 0.0], [0.0, 1.0]])}, "non-finite QP data"),
    ({"l": np.array([np.nan, -1.0])}, "non-finite QP data"),
    ({"H": np.array([[0.0, 0.0], [0.0, 1.0]])}, "QP Hessian has a non-positive diagonal entry"),
])
def test_invalid_data_fails_without_raising(bad, status):
    data = dict(H=np.eye(2), g=np.zeros(2), C=np.eye(2), l=-np.ones(2), u=np.ones(2))
    data.update(bad)
    res = DenseQP(2, np.eye(2, dtype=bool), 1e-6, 100).solve(**data)
    assert not res.ok and res.x is None and res.y is None and res.status == status and res.iterations == 0


def test_infinite_bounds_are_allowed():
    H, g, C, _, _, c = box_qp(4, -1.0, 1.0)
    res = DenseQP(4, np.eye(4, dtype=bool), 1e-9, 10000).solve(H, g, C, np.full(4, -np.inf), np.full(4, np.inf))
    assert res.ok
    np.testing.assert_allclose(res.x, c, atol=1e-7)


def test_cold_start_retry_after_a_stalled_warm_start():
    """A warm start far from the optimum with a far-off rho does not converge within max_iter;
    the cold start (zeros, RHO0) then solves: ok, retried, both attempts' iterations counted."""
    n = 10
    H, g, C, l, u, c = box_qp(n, -1.0, 1.0)
    qp = DenseQP(n, np.eye(n, dtype=bool), 1e-9, 60)
    cold = DenseQP(n, np.eye(n, dtype=bool), 1e-9, 60).solve(H, g, C, l, u)
    assert cold.ok and not cold.retried
    res = qp.solve(H, g, C, l, u, x0=np.full(n, 1e6), y0=np.full(n, -1e6), rho=1e6)
    assert res.ok and res.retried
    assert res.iterations > cold.iterations  # the stalled attempt's iterations are included
    np.testing.assert_allclose(res.x, np.clip(c, -1.0, 1.0), atol=1e-6)


def test_no_retry_when_the_first_attempt_was_a_cold_start():
    n = 10
    H, g, C, l, u, _ = box_qp(n, -1.0, 1.0)
    res = DenseQP(n, np.eye(n, dtype=bool), 1e-12, 2).solve(H, g, C, l, u)  # cannot converge in 2 iterations
    assert not res.ok and not res.retried and res.x is None and res.status != "solved"


def reference_solve(state: dict, H, g, C, l, u, x0, y0, rho, eps, max_iter):
    """DenseQP's pre-conditioning and OSQP calls through osqp's public wrapper (update,
    update_settings, warm_start, solve), as the controller made them before they were unrolled."""
    n = H.shape[0]
    D = 1.0 / np.sqrt(np.diag(H))
    CD = C * D
    rn = np.sqrt(np.einsum("ij,ij->i", CD, CD))
    rn[rn == 0.0] = 1.0
    CD /= rn[:, None]
    rows, cols = np.triu_indices(n)
    order = np.lexsort((rows, cols))
    rows, cols = rows[order], cols[order]
    Px = (H[rows, cols] * D[rows]) * D[cols]
    cr, cc = np.nonzero(state["mask"])
    order = np.lexsort((cr, cc))
    cr, cc = cr[order], cc[order]
    Cx = CD[cr, cc]
    q, ls, us = D * g, l / rn, u / rn
    z0 = np.zeros(n) if x0 is None else x0 / D
    w0 = np.zeros(C.shape[0]) if y0 is None else y0 * rn
    rho = RHO0 if rho is None else float(rho)
    if state.get("solver") is None:
        P = sparse.csc_matrix((Px, (rows, cols)), shape=(n, n))
        A = sparse.csc_matrix((Cx, (cr, cc)), shape=C.shape)
        state["solver"] = s = osqp.OSQP()
        s.setup(P, q, A, ls, us, eps_abs=eps, eps_rel=eps, max_iter=max_iter, polishing=False, verbose=False,
                warm_starting=True, adaptive_rho=True, scaling=25, check_termination=5, rho=rho)
    else:
        state["solver"].update(Px=Px, Ax=Cx, q=q, l=ls, u=us)
        state["solver"].update_settings(rho=rho)
    state["solver"].warm_start(x=z0, y=w0)
    r = state["solver"].solve(raise_error=False)
    return D * r.x, r.y / rn, int(r.info.iter), str(r.info.status), float(r.info.rho_estimate)


@pytest.mark.parametrize("m_eq", [0, 2])
def test_direct_osqp_calls_equal_the_public_wrapper_bit_for_bit(m_eq):
    """Along a warm-started sequence of slowly changing QPs (as the controller makes them, rho
    carried): the same x, y, iterations, rho. With box rows only (m_eq = 0, the momentum-based
    QP's shape) most solves start at OSQP's current rho, where DenseQP skips update_rho (OSQP
    would refactor the same KKT matrix); with equality rows the rho changes every solve."""
    rng = np.random.default_rng(4)
    n = 12
    mask = np.vstack([np.eye(n, dtype=bool), np.zeros((m_eq, n), dtype=bool)])
    mask[n:, 4:] = True
    M = rng.standard_normal((6, n)) * np.r_[np.full(4, 1e-2), np.full(n - 4, 10.0)]
    E = rng.standard_normal((m_eq, n - 4))
    rho_kept = 0
    qp, ref = DenseQP(n, mask, 1e-6, 10000), {"mask": mask}
    x = y = rho = None
    x_ref = y_ref = rho_ref = None
    for k in range(40):
        Mk = M + 0.01 * np.sin(0.3 * k) * rng.standard_normal(M.shape)
        H = 2.0 * Mk.T @ Mk + np.diag(np.r_[np.full(4, 0.02), np.full(n - 4, 110.0)])
        g = 2.0 * Mk.T @ (rng.standard_normal(6) + np.cos(0.2 * k))
        C = np.zeros((n + m_eq, n))
        C[:n] = np.eye(n)
        C[n:, 4:] = E
        e = E @ (0.01 * rng.standard_normal(n - 4))
        l, u = np.r_[np.full(4, -100.0), np.full(n - 4, -0.8), e], np.r_[np.full(4, 100.0), np.full(n - 4, 0.8), e]
        rho_kept += qp._ext is not None and qp._ext.get_settings().rho == rho
        res = qp.solve(H, g, C, l, u, x, y, rho)
        xr, yr, it, status, rho_r = reference_solve(ref, H, g, C, l, u, x_ref, y_ref, rho_ref, 1e-6, 10000)
        assert res.ok and status == "solved" and not res.retried
        assert np.array_equal(res.x, xr) and np.array_equal(res.y, yr), k
        assert res.iterations == it and res.rho == rho_r, k
        x, y, rho = res.x, res.y, res.rho
        x_ref, y_ref, rho_ref = xr, yr, rho_r
    assert (rho_kept > 20) if m_eq == 0 else (rho_kept < 5), rho_kept  # both paths of _solve_once taken


def test_same_sequence_same_numbers():
    """Two solvers fed the same sequence agree bit for bit (the controller's determinism)."""
    rng = np.random.default_rng(2)
    n = 8
    A = rng.standard_normal((8, n))
    H = A.T @ A + np.eye(n)
    a, b = DenseQP(n, np.eye(n, dtype=bool), 1e-7, 1000), DenseQP(n, np.eye(n, dtype=bool), 1e-7, 1000)
    wa = wb = (None, None, None)
    for _ in range(10):
        g = rng.standard_normal(n)
        ra = a.solve(H, g, np.eye(n), -np.ones(n), np.ones(n), *wa)
        rb = b.solve(H, g, np.eye(n), -np.ones(n), np.ones(n), *wb)
        assert np.array_equal(ra.x, rb.x) and np.array_equal(ra.y, rb.y) and ra.iterations == rb.iterations
        wa, wb = (ra.x, ra.y, ra.rho), (rb.x, rb.y, rb.rho)
        g = g + 0.1
