"""The QP (7), solved by OSQP: the only place OSQP is called.

    minimise ½ xᵀ H x + gᵀ x   s.t.   l <= C x <= u

H (dense, upper triangle kept) and C have a FIXED sparsity pattern chosen at construction
(every entry of H's upper triangle; C's pattern given by a mask), so OSQP is set up once and
then only updated and warm-started. Each solve starts from the step size rho and the warm start
given by the caller (the previous solution and OSQP's rho estimate, carried in the controller
state). The result is a function of (H, g, C, l, u, warm start) and, at the round-off level, of
the QPs solved before: OSQP rescales an update with the previous problem's scaling (the
controller FMU therefore replays the last QPs after a state restore, see fmus/controller_fmu.py).
A solver failure never raises: :meth:`DenseQP.solve` returns ``ok = False`` with OSQP's status
and the caller applies its safe input.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import osqp
from scipy import sparse

from .linalg import _all, _or


@dataclass(frozen=True)
class QPResult:
    """x: solution (or None); y: constraint duals (None if not solved; y_i != 0 means row i of
    l <= C x <= u is active: < 0 at the lower, > 0 at the upper bound); ok: solved to tolerance;
    status: OSQP status text; iterations; solve_time_s: wall time of the OSQP call [s];
    rho: OSQP's estimate of the best step size at the end (the next solve starts from it);
    retried: the warm-started solve did not converge and a cold-started one ran after it;
    row_tol: per row of l <= C x <= u, how far OSQP's termination criterion lets C x lie outside
    [l, u], in the row's own units (None if not solved): OSQP stops when the primal residual
    |Ã ζ − z|∞ <= eps_abs + eps_rel·max(|Ã ζ|∞, |z|∞) on the problem it is given (rows of C scaled
    to unit norm by rn, variables x = D ζ), so row i of C x may exceed its bound by
    rn_i·(eps_abs + eps_rel·max(|Ã ζ|∞, |z|∞)) with z = clip(Ã ζ, l/rn, u/rn)."""

    x: np.ndarray | None
    ok: bool
    status: str
    iterations: int
    solve_time_s: float
    y: np.ndarray | None = None
    rho: float | None = None
    retried: bool = False
    row_tol: np.ndarray | None = None


try:  # numpy.einsum without its Python wrapper (numpy.einsum calls it so when optimize=False)
    from numpy._core.multiarray import c_einsum as _einsum
except ImportError:
    _einsum = np.einsum


def _abs_max(x: np.ndarray) -> float:
    """max |x_i| (0 for an empty x), as numpy.abs(x).max(initial=0.0)."""
    return float(np.maximum.reduce(np.abs(x))) if x.size else 0.0


def _as_slice(index: np.ndarray):
    """A slice for a contiguous run of indices (a view instead of a copy), else the index array."""
    if index.size == 0:
        return slice(0, 0)
    if np.array_equal(index, np.arange(index[0], index[-1] + 1)):
        return slice(int(index[0]), int(index[-1]) + 1)
    return index


#: OSQP's step size at the start of every solve (OSQP's default); adaptive rho may change it within a solve
RHO0 = 0.1


class DenseQP:
    """An OSQP problem of fixed size and pattern, updated every control step.

    After the first solve (OSQP's set-up) every solve calls the OSQP extension directly, in the
    order and with the data osqp.OSQP.update / update_settings(rho=...) / warm_start / solve
    would pass (bounds clipped to ±OSQP_INFTY, vectors before matrices): the same solver
    state, without the wrapper's per-call Python work."""

    def __init__(self, n_var: int, C_mask: np.ndarray, eps: float, max_iter: int):
        self.n = n_var
        rows, cols = np.triu_indices(n_var)
        order = np.lexsort((rows, cols))  # CSC: column-major
        self._P_rows, self._P_cols = rows[order], cols[order]
        P_indptr = np.searchsorted(self._P_cols, np.arange(n_var + 1))
        self._P = sparse.csc_matrix((np.ones(rows.size), self._P_rows, P_indptr), shape=(n_var, n_var))
        self._P_flat = self._P_rows * n_var + self._P_cols  # H.take(_P_flat) = H[_P_rows, _P_cols]
        C_mask = np.asarray(C_mask, dtype=bool)
        cr, cc = np.nonzero(C_mask)
        order = np.lexsort((cr, cc))
        self._C_rows, self._C_cols = cr[order], cc[order]
        C_indptr = np.searchsorted(self._C_cols, np.arange(n_var + 1))
        self._C = sparse.csc_matrix((np.ones(cr.size), self._C_rows, C_indptr), shape=C_mask.shape)
        self._C_flat = self._C_rows * n_var + self._C_cols
        self.m = C_mask.shape[0]
        # rows of C with one entry (the box rows): their norm is that entry's magnitude, √(c²);
        # the other rows' norms are summed by einsum (row by row, as over the whole matrix)
        nnz = C_mask.sum(axis=1)
        single, multi = np.flatnonzero(nnz == 1), np.flatnonzero(nnz != 1)
        self._single_flat = single * n_var + C_mask[single].argmax(axis=1)
        self._single_rows, self._multi_rows = _as_slice(single), _as_slice(multi)
        self._eps, self._max_iter = eps, max_iter
        self._solver: Any = None  # osqp.OSQP, after set-up
        self._ext: Any = None  # the OSQP extension's solver object, after set-up
        self._infty = float(osqp.constant("OSQP_INFTY"))

    def solve(self, H: np.ndarray, g: np.ndarray, C: np.ndarray, l: np.ndarray, u: np.ndarray,
              x0: np.ndarray | None = None, y0: np.ndarray | None = None, rho: float | None = None) -> QPResult:
        """Solve from the warm start (x0, y0) and rho; if that does not converge, solve once more
        from a cold start (zeros, RHO0) — a warm start far from the new optimum can stall ADMM
        (found by the closed-loop falsification: 10000 iterations from a 1.78° tilt, 480 cold).
        The result's iterations count both attempts; ``retried`` says whether the second ran."""
        res = self._solve_once(H, g, C, l, u, x0, y0, rho)
        if res.ok or (x0 is None and y0 is None and (rho is None or rho == RHO0)):
            return res
        cold = self._solve_once(H, g, C, l, u, None, None, None)
        return QPResult(cold.x, cold.ok, cold.status, res.iterations + cold.iterations,
                        res.solve_time_s + cold.solve_time_s, cold.y, cold.rho, True, cold.row_tol)

    def _solve_once(self, H, g, C, l, u, x0, y0, rho) -> QPResult:
        """One OSQP solve from the warm start (x0, y0) (zeros if None) and step size rho (RHO0 if None).

        The problem handed to OSQP is pre-conditioned (same minimiser, exactly): variables
        x = D z with D = diag(H)^(-1/2) (Jacobi), and every row of C scaled to unit norm. The
        task-based Hessian spans ~9 decades (u1 in N/s, u2 in rad/s behind K̃ J_h^s); without
        this OSQP needed p50 115 / p99 3000 iterations on Task 1 and hit max_iter, with it and
        the carried rho p50 25 / max 180. x and y are returned in the original variables.
        """
        if not (_all(np.isfinite(H)) and _all(np.isfinite(g)) and _all(np.isfinite(C))
                and not _or(np.isnan(l)) and not _or(np.isnan(u))):
            return QPResult(None, False, "non-finite QP data", 0, 0.0)
        dH = H.diagonal()
        if _or(dH <= 0.0):
            return QPResult(None, False, "QP Hessian has a non-positive diagonal entry", 0, 0.0)
        D = 1.0 / np.sqrt(dH)
        CD = C * D
        rn = np.empty(self.m)  # row norms √(Σ_j (C_ij D_j)²)
        c = CD.take(self._single_flat)
        rn[self._single_rows] = np.sqrt(c * c)
        multi = CD[self._multi_rows]
        if multi.size:
            rn[self._multi_rows] = np.sqrt(_einsum("ij,ij->i", multi, multi))
        rn[rn == 0.0] = 1.0
        CD /= rn[:, None]
        # P's upper triangle (CSC order) of D H D, the product taken as (H_ij D_i) D_j
        Px = (H.take(self._P_flat) * D.take(self._P_rows)) * D.take(self._P_cols)
        Cx = CD.take(self._C_flat)
        q, ls, us = D * g, l / rn, u / rn
        z0 = np.zeros(self.n) if x0 is None else x0 / D
        w0 = np.zeros(self.m) if y0 is None else y0 * rn
        rho = RHO0 if rho is None else float(rho)
        t0 = time.perf_counter()
        try:
            if self._solver is None:
                self._solver = osqp.OSQP()
                P = self._P.copy()
                P.data = Px
                Cm = self._C.copy()
                Cm.data = Cx
                self._solver.setup(P, q, Cm, ls, us, eps_abs=self._eps, eps_rel=self._eps, max_iter=self._max_iter,
                                   polishing=False, verbose=False, warm_starting=True, adaptive_rho=True,
                                   scaling=25, check_termination=5, rho=rho)
                self._ext = self._solver._solver
            else:  # osqp.OSQP.update(Px=, Ax=, q=, l=, u=) and update_settings(rho=), unrolled
                ext = self._ext
                ext.update_data_vec(q=q, l=np.maximum(ls, -self._infty), u=np.minimum(us, self._infty))
                ext.update_data_mat(P_x=Px, P_i=None, A_x=Cx, A_i=None)
                if ext.get_settings().rho != rho:  # (the same rho: OSQP would refactor the same KKT matrix)
                    ext.update_rho(rho)
            self._ext.warm_start(z0, w0)
            self._ext.solve()
            info, solution = self._ext.info, self._ext.solution
            status, iterations, z = str(info.status), int(info.iter), solution.x
        except Exception as exc:  # OSQP raises on invalid data; never propagate
            return QPResult(None, False, f"osqp error: {exc}", 0, time.perf_counter() - t0)
        dt = time.perf_counter() - t0
        ok = status == "solved" and z is not None and bool(_all(np.isfinite(z)))
        if not ok:
            return QPResult(None, False, status, iterations, dt)
        # the primal tolerance OSQP's termination allows, per row in the row's own units
        Az = CD.dot(z)
        zp = np.minimum(np.maximum(Az, ls), us)
        eps_prim = self._eps + self._eps * max(_abs_max(Az), _abs_max(zp))
        return QPResult(D * z, True, status, iterations, dt, solution.y / rn, float(info.rho_estimate),
                        row_tol=rn * eps_prim)
