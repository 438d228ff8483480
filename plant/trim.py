"""The trim of :class:`plant.dart_plant.JetPlant`: the thrusts within their bounds that best
balance gravity, by an exact box-constrained least squares. numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import product

import numpy as np


@dataclass(frozen=True)
class Trim:
    """Thrusts that best balance gravity at a state: argmin |A T − m g e3| s.t. T_min <= T <= T_max.

    T [N]; residual = |A T − m g e3| [N, N m mixed 2-norm]; wrench_error (6,) = A T − m g e3.
    """

    T: np.ndarray
    residual: float
    wrench_error: np.ndarray = field(repr=False)


def bounded_least_squares(A: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """argmin |A x − b| s.t. lo <= x <= hi, exactly, by enumerating active sets (small x only).

    For each assignment of every variable to {free, at lo, at hi}, the free ones solve the
    reduced unconstrained problem; the best feasible candidate is the optimum (the problem is
    convex and its minimiser is one of the candidates).
    """
    m = A.shape[1]
    best, best_cost = None, math.inf
    for assign in product((0, 1, 2), repeat=m):
        x = np.where(np.array(assign) == 1, lo, hi).astype(float)
        free = np.array([a == 0 for a in assign])
        if free.any():
            rhs = b - A[:, ~free] @ x[~free]
            x[free] = np.linalg.lstsq(A[:, free], rhs, rcond=None)[0]
            if np.any(x < lo - 1e-12) or np.any(x > hi + 1e-12):
                continue
        cost = float(np.sum((A @ x - b) ** 2))
        if cost < best_cost - 1e-15:
            best, best_cost = np.clip(x, lo, hi), cost
    if best is None:  # every cost non-finite
        raise ValueError("bounded_least_squares: no candidate has a finite cost; expected finite A, b, lo, hi")
    return best
