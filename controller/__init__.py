"""The paper's two flight controllers (numpy, pinocchio, OSQP). Importing any part of jetcub pins
the floating-point environment first (:mod:`controller.numerics`: same numbers on every x86-64)."""

from . import numerics as _numerics

_numerics.pin()
