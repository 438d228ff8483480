"""The numerical kernels of the control step: numpy reductions and LAPACK routines without their
Python wrappers, the pseudo-inverse and singular values of a wide matrix, 3-vector helpers.

Each one computes what the numpy function it stands for computes, operation for operation (the
same values, bit for bit); only the per-call overhead is gone (a step calls them dozens of times).
The underscore names are the package's own (controller.laws, controller.algebra, controller.qp,
controller.evidence), not an API.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np


# --- reductions as ndarray.all/any/max/sum run them (the ufunc's reduce over every axis), without
# the methods' Python wrappers
def _all(x) -> bool:
    """x.all() as ndarray.all computes it (logical_and over every axis), without its Python wrapper."""
    return np.logical_and.reduce(x, axis=None)


def _or(x) -> bool:
    """x.any(), likewise (logical_or over every axis)."""
    return np.logical_or.reduce(x, axis=None)


def _max(x):
    return np.maximum.reduce(x, axis=None)


def _sum(x):
    return np.add.reduce(x, axis=None)


def _any(x) -> bool:
    return bool(_or(x)) if isinstance(x, np.ndarray) else bool(np.any(x))


# --- numpy's LAPACK gufuncs without numpy.linalg's per-call wrapper (argument checks, error-state
# context): the same routines and results; a non-finite result (singular matrix, no convergence)
# is recomputed through numpy.linalg, which raises its usual LinAlgError.
try:
    from numpy.linalg import _umath_linalg as _lapack

    def _inv(a: np.ndarray) -> np.ndarray:
        r = _lapack.inv(a, signature="d->d")
        return r if _all(np.isfinite(r)) else np.linalg.inv(a)

    def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        r = _lapack.solve1(a, b, signature="dd->d")
        return r if _all(np.isfinite(r)) else np.linalg.solve(a, b)

    def _eigh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w, v = _lapack.eigh_lo(a, signature="d->dd")
        if _all(np.isfinite(w)):
            return w, v
        w, v = np.linalg.eigh(a)
        return w, v

    def _eigvalsh(a: np.ndarray) -> np.ndarray:
        w = _lapack.eigvalsh_lo(a, signature="d->d")
        return w if _all(np.isfinite(w)) else np.linalg.eigvalsh(a)
except (ImportError, AttributeError):  # another numpy layout: the public functions
    _inv, _solve, _eigvalsh = np.linalg.inv, np.linalg.solve, np.linalg.eigvalsh

    def _eigh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w, v = np.linalg.eigh(a)
        return w, v

# numpy.clip's ufunc (numpy.clip adds argument handling around it)
_umath = getattr(getattr(np, "_core", None), "umath", None)
_clip: Callable[..., np.ndarray] = getattr(_umath, "clip", None) or np.clip


def damped_pinv(J: np.ndarray, eps: float) -> np.ndarray:
    """J†: Moore–Penrose pseudo-inverse (eps = 0) or Jᵀ(JJᵀ + eps² 1)⁻¹, for a wide J."""
    return pinv_and_singular_values(J, eps)[0]


def pinv_and_singular_values(J: np.ndarray, eps: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(J†, singular values of J descending) for a wide J (rows <= columns) from the symmetric
    eigen-decomposition JJᵀ = V Λ Vᵀ: σ = √λ and J† = Jᵀ V diag(1/λ) Vᵀ over the λ above
    numpy.linalg.pinv's cut-off (rcond = 1e-15 of σ_max, i.e. λ > 1e-30 λ_max) — the Moore–Penrose
    inverse for any rank; with eps > 0 the damped Jᵀ(JJᵀ + eps² 1)⁻¹. One 3x3 eigh instead of
    the SVD of a 3x25 matrix."""
    lam, V = _eigh(J @ J.T)
    lam = np.maximum(lam, 0.0)
    sv = np.sqrt(lam[::-1])
    if eps > 0.0:
        inv = 1.0 / (lam + eps**2)
    else:
        cut = 1e-30 * max(float(lam[-1]), 0.0)
        inv = np.array([1.0 / x if x > cut else 0.0 for x in lam.tolist()])
    return J.T @ (V * inv).dot(V.T), sv


def singular_values_wide(M: np.ndarray) -> np.ndarray:
    """Singular values of a wide M, descending, from the eigenvalues of MMᵀ (relative accuracy
    ~1e-16·(σ_1/σ_i)²: ample for the rank checks, whose σ_6/σ_1 stays above 1e-2)."""
    lam = _eigvalsh(M @ M.T)
    return np.sqrt(np.maximum(lam[::-1], 0.0))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for 3-vectors (numpy.cross costs ~40 µs a call)."""
    a0, a1, a2 = a.tolist() if isinstance(a, np.ndarray) else a
    b0, b1, b2 = b.tolist() if isinstance(b, np.ndarray) else b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _vee_skew(A: np.ndarray) -> np.ndarray:
    """(skew(A))^∨ = vee(skew_part(A)) of a 3x3 A, elementwise as frames.vee and frames.skew_part
    compute it (½ of the differences of ½(A − Aᵀ)), on Python floats."""
    (_, a01, a02), (a10, _, a12), (a20, a21, _) = A.tolist()
    return np.array([0.5 * (0.5 * (a21 - a12) - 0.5 * (a12 - a21)), 0.5 * (0.5 * (a02 - a20) - 0.5 * (a20 - a02)),
                     0.5 * (0.5 * (a10 - a01) - 0.5 * (a01 - a10))])


# Products: ndarray.dot where both matrix operands are stored in one block (C or F order; it makes
# the same BLAS call as matmul then, and costs a quarter of matmul's call overhead); matmul (@)
# where a matrix operand is a strided block of a larger array (Λ_b = Λ[:, :6], A[3:], ...), as
# before: ndarray.dot would copy the block first, and BLAS may round a product differently for
# another leading dimension.
def _contiguous(a) -> np.ndarray:
    """``a`` as a float array stored in one block (C or F order): the step multiplies with
    ndarray.dot, which equals matmul for such arrays (for a strided block the two can round
    differently); a strided input is copied."""
    a = np.asarray(a, dtype=float)
    return a if a.flags.c_contiguous or a.flags.f_contiguous else np.ascontiguousarray(a)


def _norm(x: np.ndarray) -> float:
    """|x|_2 (Frobenius for a matrix) exactly as numpy.linalg.norm computes it: √(x·x), x flattened."""
    x = x.ravel()
    return math.sqrt(x.dot(x))


_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


#: h_j, ḣ_j, ḧ_j of a constant posture reference (FlightController.posture_momentum): zero, shared and read-only
_NO_JOINT_MOMENTUM = np.zeros(3)
_NO_JOINT_MOMENTUM.flags.writeable = False


def _minus(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a − b, skipped for b = _NO_JOINT_MOMENTUM (x − 0 is x, bit for bit, for every float x)."""
    return a if b is _NO_JOINT_MOMENTUM else a - b
