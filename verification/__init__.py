"""The verification layer of jetcub (robot description, loops, requirements, Lemma 1, searches,
the pipeline and the ``jetcub`` CLI; docs/architecture.md). Importing it pins the floating-point
environment first (:mod:`controller.numerics`)."""

from controller import numerics as _numerics

_numerics.pin()
