"""Truncated Taylor jets of a function of time and the 7th-order smoothstep as jets: the exact
derivative arithmetic the scenario references (controller.references) are built from.

A :class:`Jet` holds (f, f', f'', f''') of a function of t with exact jet arithmetic: the
Leibniz rule for products, Faà di Bruno's formula for sin/cos (:func:`jsin`, :func:`jcos`);
:func:`body_rate_jets` evaluates the ZYX body angular velocity ω of three angle jets in jet
arithmetic, which gives ω, ω̇, ω̈ exactly (to rounding). No finite differences anywhere.

Smoothness: the 7th-order smoothstep s(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷ (s', s'', s''' vanish at
τ = 0 and τ = 1), as a jet of t (:func:`smoothstep_jet`) and integrated
(:func:`smoothstep_integral_jet`), makes positions and angles C³ in time.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

# ---------------------------------------------------------------------------------------------
# Truncated Taylor jets: (f, f', f'', f''') of a function of t
# ---------------------------------------------------------------------------------------------

_BINOM = ((1,), (1, 1), (1, 2, 1), (1, 3, 3, 1))
ORDER = 3  # highest derivative carried by the position and angle jets

# Speed: a reference is sampled once or twice per control step, so the jet arithmetic below is
# unrolled by order (no generators) and skips the float conversion of values that are Python
# floats already. Every value is the same IEEE operation, in the same order, as the generic
# rule it unrolls: the Leibniz rule (fg)^(k) = Σ_j C(k, j) f^(j) g^(k−j) summed from 0 left to
# right (each term (C(k, j)·f^(j))·g^(k−j)) and Faà di Bruno's formula in _compose.


def _new_jet(d: tuple) -> Jet:
    """A Jet holding the tuple ``d`` of Python floats as it is."""
    j = object.__new__(Jet)
    j.d = d
    return j


def _leibniz(a: tuple, b: tuple) -> tuple:
    """(fg)^(k) = Σ_j C(k, j) f^(j) g^(k−j), k < min(len a, len b), summed as ``sum`` does (from 0)."""
    n = min(len(a), len(b))
    a0, b0 = a[0], b[0]
    if n == 1:
        return (0.0 + a0 * b0,)
    a1, b1 = a[1], b[1]
    if n == 2:
        return (0.0 + a0 * b0, 0.0 + a0 * b1 + a1 * b0)
    a2, b2 = a[2], b[2]
    if n == 3:
        return (0.0 + a0 * b0, 0.0 + a0 * b1 + a1 * b0, 0.0 + a0 * b2 + 2 * a1 * b1 + a2 * b0)
    a3, b3 = a[3], b[3]
    return (0.0 + a0 * b0, 0.0 + a0 * b1 + a1 * b0, 0.0 + a0 * b2 + 2 * a1 * b1 + a2 * b0,
            0.0 + a0 * b3 + 3 * a1 * b2 + 3 * a2 * b1 + a3 * b0)


class Jet:
    """Value and time derivatives d = (f, f', ..., f^(n)), n <= 3, with exact arithmetic.

    Binary operations truncate to the lower order of the operands; :meth:`deriv` drops one order.
    """

    __slots__ = ("d",)
    __array_ufunc__ = None  # numpy scalars defer to Jet's reflected operators

    def __init__(self, d: Iterable[float]):
        self.d = tuple(float(x) for x in d)

    @property
    def order(self) -> int:
        return len(self.d) - 1

    @staticmethod
    def const(c: float, order: int = ORDER) -> Jet:
        return _new_jet((float(c),) + (0.0,) * order)

    @staticmethod
    def time(t: float, order: int = ORDER) -> Jet:
        return _new_jet(((float(t), 1.0) + (0.0,) * order)[: order + 1])

    def deriv(self) -> Jet:
        """Jet of f' (one order less)."""
        return _new_jet(self.d[1:])

    @staticmethod
    def integral(value: float, dj: Jet) -> Jet:
        """Jet of F with F = value and F' given by the jet dj (order raised by one, max 3)."""
        return _new_jet((float(value),) + dj.d[:ORDER])

    def _n(self, o: Jet) -> int:
        return min(len(self.d), len(o.d))

    def __add__(self, o):
        """f + g (truncated to the lower order) or f + c for a number c."""
        a = self.d
        if isinstance(o, Jet):
            b = o.d
            if len(a) == 4 and len(b) == 4:
                return _new_jet((a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]))
            return _new_jet(tuple(x + y for x, y in zip(a, b)))
        return _new_jet((float(a[0] + o),) + a[1:])

    __radd__ = __add__

    def __neg__(self):
        return _new_jet(tuple([-a for a in self.d]))

    def __sub__(self, o):
        return self + (-o)

    def __rsub__(self, o):
        return (-self) + o

    def __mul__(self, o):
        """f g (Leibniz rule, truncated to the lower order) or c f for a number c."""
        if isinstance(o, Jet):
            return _new_jet(_leibniz(self.d, o.d))
        return _new_jet(tuple([float(o * a) for a in self.d]))

    __rmul__ = __mul__

    def __truediv__(self, c: float):
        return _new_jet(tuple([float(a / c) for a in self.d]))

    def _compose(self, g) -> Jet:
        """Jet of g(f) from g0..g3 = g, g', g'', g''' at f (Faà di Bruno up to order 3)."""
        return _new_jet(_faa_di_bruno(self.d, g))


def _faa_di_bruno(u: tuple, g) -> tuple:
    """(g∘f)^(k), k < len(u), from u = (f, f', f'', f''') and g0..g3 = g, g', g'', g''' at f."""
    h = [g[0]]
    if len(u) > 1:
        h.append(g[1] * u[1])
    if len(u) > 2:
        h.append(g[2] * u[1] ** 2 + g[1] * u[2])
    if len(u) > 3:
        h.append(g[3] * u[1] ** 3 + 3.0 * g[2] * u[1] * u[2] + g[1] * u[3])
    return tuple(h)


def jsin(u: Jet) -> Jet:
    s, c = math.sin(u.d[0]), math.cos(u.d[0])
    return u._compose((s, c, -s, -c))


def jcos(u: Jet) -> Jet:
    s, c = math.sin(u.d[0]), math.cos(u.d[0])
    return u._compose((c, -s, -c, s))


def body_rate_jets(r: Jet, p: Jet, y: Jet) -> list[Jet]:
    """Jets (order = angle order − 1) of the ZYX body angular velocity ω with R(rpy)ᵀṘ = S(ω):
    [ṙ − ẏ sin p, ṗ cos r + ẏ cos p sin r, −(ṗ sin r) + ẏ cos p cos r], in jet arithmetic on the
    value tuples (the same operations as with Jet objects; a − b as a + (−b), as Jet does)."""
    dr, dp, dy = r.d[1:], p.d[1:], y.d[1:]
    s, c = math.sin(r.d[0]), math.cos(r.d[0])
    sr, cr = _faa_di_bruno(r.d, (s, c, -s, -c)), _faa_di_bruno(r.d, (c, -s, -c, s))
    s, c = math.sin(p.d[0]), math.cos(p.d[0])
    sp, cp = _faa_di_bruno(p.d, (s, c, -s, -c)), _faa_di_bruno(p.d, (c, -s, -c, s))
    dy_cp = _leibniz(dy, cp)
    w0 = [a + -b for a, b in zip(dr, _leibniz(dy, sp))]
    w1 = [a + b for a, b in zip(_leibniz(dp, cr), _leibniz(dy_cp, sr))]
    w2 = [-a + b for a, b in zip(_leibniz(dp, sr), _leibniz(dy_cp, cr))]
    return [_new_jet(tuple(w0)), _new_jet(tuple(w1)), _new_jet(tuple(w2))]


# ---------------------------------------------------------------------------------------------
# 7th-order smoothstep and its integral, as jets of t
# ---------------------------------------------------------------------------------------------

_P = np.polynomial.polynomial
_SMOOTH = np.array([0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0])  # s(τ), coefficients of τ^k
_SMOOTH_INT = _P.polyint(_SMOOTH)  # S(τ) = ∫_0^τ s = 7τ⁵ − 14τ⁶ + 10τ⁷ − 2.5τ⁸, S(1) = 1/2
_SMOOTH_D = [_SMOOTH] + [_P.polyder(_SMOOTH, k) for k in range(1, ORDER + 1)]
_SMOOTH_INT_D = [_SMOOTH_INT] + [_P.polyder(_SMOOTH_INT, k) for k in range(1, ORDER + 1)]
# the same coefficients as Python floats, for the scalar Horner evaluation of _polyval
_SMOOTH_D_F = tuple(tuple(float(x) for x in c) for c in _SMOOTH_D)
_SMOOTH_INT_D_F = tuple(tuple(float(x) for x in c) for c in _SMOOTH_INT_D)


def _polyval(x: float, c: tuple) -> float:
    """Σ_k c_k x^k for a scalar x: numpy.polynomial.polynomial.polyval's Horner scheme, operation
    for operation (the same result, without its array set-up)."""
    c0 = c[-1] + x * 0
    for ci in c[-2::-1]:
        c0 = ci + c0 * x
    return c0


def smoothstep(tau: float) -> float:
    """s(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷ on [0, 1], 0 before, 1 after."""
    tau = min(max(tau, 0.0), 1.0)
    return float(_polyval(tau, _SMOOTH_D_F[0]))


def smoothstep_jet(t: float, t0: float, T: float) -> Jet:
    """Jet in t of s((t − t0)/T): 0 → 1 over [t0, t0 + T] [s]."""
    tau = (t - t0) / T
    if tau <= 0.0:
        return Jet.const(0.0)
    if tau >= 1.0:
        return Jet.const(1.0)
    return _new_jet(tuple([float(_polyval(tau, c) / T**k) for k, c in enumerate(_SMOOTH_D_F)]))


def smoothstep_integral_jet(t: float, t0: float, T: float) -> Jet:
    """Jet in t of ∫_{t0}^{t} s((u − t0)/T) du [s]: 0 before t0, t − t0 − T/2 after t0 + T."""
    tau = (t - t0) / T
    if tau <= 0.0:
        return Jet.const(0.0)
    if tau >= 1.0:
        return Jet((t - t0 - 0.5 * T, 1.0, 0.0, 0.0))
    return _new_jet(tuple([float(_polyval(tau, c) * T ** (1 - k)) for k, c in enumerate(_SMOOTH_INT_D_F)]))

def smoothstep_values(tau: np.ndarray) -> np.ndarray:
    """s(τ) at the points ``tau`` (an array in [0, 1]; no clamping), by numpy's polyval."""
    return _P.polyval(tau, _SMOOTH)
