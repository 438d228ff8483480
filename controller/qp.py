"""The QP (7), solved by OSQP: the only place OSQP is called.

    minimise ½ xᵀ H x + gᵀ x   s.t.   l <= C x <= u

H (dense, upper triangle kept) and C have a FIXED sparsity pattern chosen at construction
(every entry of H's upper triangle; C's pattern given by a mask), so OSQP is set up once and
then only updated and warm-started. Each solve starts from the step size rho and the warm start
given by the caller (the previous solution and OSQP's rho estimate, carried in the controller state), so the result is a
pure function of (H, g, C, l, u, warm start): two solvers with different histories agree bit
for bit, and an FMU state restore reproduces the run. A solver failure never raises: :meth:`DenseQP.solve`
returns ``ok = False`` with OSQP's status and the caller applies its safe input.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import osqp
from scipy import sparse


@dataclass(frozen=True)
class QPResult:
    """x: solution (or None); y: constraint duals (None if not solved; y_i != 0 means row i of
    l <= C x <= u is active: < 0 at the lower, > 0 at the upper bound); ok: solved to tolerance;
    status: OSQP status text; iterations; solve_time_s: wall time of the OSQP call [s];
    rho: OSQP's estimate of the best step size at the end (the next solve starts from it);
    retried: the warm-started solve did not converge and a cold-started one ran after it."""

    x: np.ndarray | None
    ok: bool
    status: str
    iterations: int
    solve_time_s: float
    y: np.ndarray | None = None
    rho: float | None = None
    retried: bool = False


#: OSQP's step size at the start of every solve (OSQP's default); adaptive rho may change it within a solve
RHO0 = 0.1


class DenseQP:
    """An OSQP problem of fixed size and pattern, updated every control step."""

    def __init__(self, n_var: int, C_mask: np.ndarray, eps: float, max_iter: int):
        self.n = n_var
        rows, cols = np.triu_indices(n_var)
        order = np.lexsort((rows, cols))  # CSC: column-major
        self._P_rows, self._P_cols = rows[order], cols[order]
        P_indptr = np.searchsorted(self._P_cols, np.arange(n_var + 1))
        self._P = sparse.csc_matrix((np.ones(rows.size), self._P_rows, P_indptr), shape=(n_var, n_var))
        C_mask = np.asarray(C_mask, dtype=bool)
        cr, cc = np.nonzero(C_mask)
        order = np.lexsort((cr, cc))
        self._C_rows, self._C_cols = cr[order], cc[order]
        C_indptr = np.searchsorted(self._C_cols, np.arange(n_var + 1))
        self._C = sparse.csc_matrix((np.ones(cr.size), self._C_rows, C_indptr), shape=C_mask.shape)
        self.m = C_mask.shape[0]
        self._eps, self._max_iter = eps, max_iter
        self._solver = None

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
                        res.solve_time_s + cold.solve_time_s, cold.y, cold.rho, True)

    def _solve_once(self, H, g, C, l, u, x0, y0, rho) -> QPResult:
        """One OSQP solve from the warm start (x0, y0) (zeros if None) and step size rho (RHO0 if None).

        The problem handed to OSQP is pre-conditioned (same minimiser, exactly): variables
        x = D z with D = diag(H)^(-1/2) (Jacobi), and every row of C scaled to unit norm. The
        task-based Hessian spans ~9 decades (u1 in N/s, u2 in rad/s behind K̃ J_h^s); without
        this OSQP needed p50 115 / p99 3000 iterations on Task 1 and hit max_iter, with it and
        the carried rho p50 25 / max 180. x and y are returned in the original variables.
        """
        if not (np.all(np.isfinite(H)) and np.all(np.isfinite(g)) and np.all(np.isfinite(C))
                and not np.any(np.isnan(l)) and not np.any(np.isnan(u))):
            return QPResult(None, False, "non-finite QP data", 0, 0.0)
        dH = np.diag(H)
        if np.any(dH <= 0.0):
            return QPResult(None, False, "QP Hessian has a non-positive diagonal entry", 0, 0.0)
        D = 1.0 / np.sqrt(dH)
        CD = C * D
        rn = np.sqrt(np.einsum("ij,ij->i", CD, CD))
        rn[rn == 0.0] = 1.0
        CD /= rn[:, None]
        Px = (H[self._P_rows, self._P_cols] * D[self._P_rows]) * D[self._P_cols]
        Cx = CD[self._C_rows, self._C_cols]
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
            else:
                self._solver.update(Px=Px, Ax=Cx, q=q, l=ls, u=us)
                self._solver.update_settings(rho=rho)
            self._solver.warm_start(x=z0, y=w0)
            res = self._solver.solve(raise_error=False)
        except Exception as exc:  # OSQP raises on invalid data; never propagate
            return QPResult(None, False, f"osqp error: {exc}", 0, time.perf_counter() - t0)
        dt = time.perf_counter() - t0
        status = str(res.info.status)
        z = res.x
        ok = status in ("solved",) and z is not None and bool(np.all(np.isfinite(z)))
        return QPResult(D * z if ok else None, ok, status, int(res.info.iter), dt,
                        res.y / rn if ok else None, float(res.info.rho_estimate) if ok else None)
