"""Requirements as Signal Temporal Logic (STL): spec files, derived signals, two independent
evaluators (rtamt's discrete-time offline monitor and plain numpy) and the running robustness.

Spec files
----------
A spec file is TOML (the suite's own: ``verification/requirements/specs/paper.toml``; a user's: any path, see
``verification/requirements/specs/example_user.toml``)::

    format = 1
    [constants]      # every number a formula uses, by name
    COM_BOUND = { from = "controller.paper.COM_ERROR_BOUND", unit = "m" }   # the Python constant
    MY_BOUND  = { value = 0.01, unit = "m", doc = "a user's own number" }   # (user specs only)
    [signals]        # derived signals: an expression over Trace rows, with its unit
    com_error_norm = { from = "norm(com_error)", unit = "m", doc = "CoM error norm" }
    [[requirement]]
    id = "TASK1-COM"
    title = "..."
    source = "Sec. IV C, Fig. 7"
      [[requirement.spec]]
      name = "throughout"
      scenarios = ["task1"]                      # or ["*"]: every run
      signals = { com_error_norm = "m" }         # what the formula reads, with units
      formula = "always[0, T] (com_error_norm < COM_BOUND)"
      figures = ["TASK1-COM"]                    # the Python figures it reproduces (optional)
      # optional: source (of this clause), doc, informational = true, nonfinite = "error"

Constants have ONE home. ``from`` names a constant of the project's Python packages
(``controller.paper`` for the paper's values, ``verification.requirements.figures`` / ``requirements`` for
ours); the loader imports it, so a formula reads the very number the Python checks use.
No threshold is written as prose: :attr:`Spec.threshold` is rendered from the formula with the
resolved values. Built-in times (windows only): ``T`` = the run's planned duration
(meta ``duration_s``), ``T_END`` = the time of its last sample [s].

Formulas: ``always[a, b] φ``, ``eventually[a, b] φ`` (a, b in s from the run's first sample,
expressions of constants; no window = the rest of the run), ``not``, ``and``, ``or``, ``->``
(or ``implies``); predicates ``e1 < e2``, ``<=``, ``>``, ``>=`` over signals, constants and
numbers with ``+ - * /``, unary ``-``, ``abs()`` and ``x[i]`` (a column). ``not``, ``always``
and ``eventually`` bind tighter than ``and`` / ``or`` / ``->``: parenthesise. Temporal operators
may be nested. Units are checked: both sides of a predicate, of ``+`` and ``-`` carry the same
unit, windows are in s; a bare number takes the unit of what it is compared with or added to.

Signal expressions (``[signals] from``): Trace rows (units from :data:`ROW_UNITS`), other
signals, constants, numbers, ``+ - * /``, comparisons (giving a bool signal), ``x[i]`` and
``norm(x)`` (per-row Euclidean norm), ``abs(x)``, ``wrapped(x)`` (angles to (−π, π], as
verification.requirements.figures), ``running_rms(x, t0)`` (RMS of x over t0 <= t_k <= t; NaN before t0),
``run_max(x, floor)`` (largest value over the run and all components, NaN ignored, at least
floor), ``nan_to_zero(x)``, ``or_zero(row, like)`` (the row; zeros shaped like ``like`` where
the controller under test does not output it: Trace meta ``absent_rows``), ``finite(x, ...)``
(bool: every component finite), ``meta(key)`` /
``meta(key, fallback_key)`` (a per-run value from the Trace meta, :data:`META_UNITS`),
``not_diverged()`` (bool: false from the meta's divergence time on).

Semantics (discrete time, one sample per control step)
------------------------------------------------------
- ``always[a, b] φ`` holds at t when φ holds at every sample t_k with t + a <= t_k <= t + b (a
  slack of 1e-6 of a period), ``eventually`` when at one. Beyond the run's last sample there are
  no samples: an ``always`` over them is vacuous (ρ = +∞), an ``eventually`` false (ρ = −∞) —
  rtamt's offline semantics. The formula is judged at the first sample.
- Robustness ρ (the signed margin, in the unit of the predicate that attains it): ``e1 < e2``
  and ``e1 <= e2`` give e2 − e1, ``>``/``>=`` e1 − e2; not: −ρ; and / always: min; or /
  eventually: max; a -> b = (not a) or b. :attr:`SpecResult.t_worst` is the sample that attains it.
- Strictness: the status is the Boolean semantics, ``<``/``>`` strict, ``<=``/``>=`` not. So
  ρ > 0 passes, ρ < 0 fails, and ρ = 0 passes exactly when the predicate that attains it is
  non-strict (a bound reached, not exceeded) — the Python figures' own strictness.
- A vector signal (a row with columns) makes the formula hold for every component: the spec is
  the conjunction over components; ρ is the worst component's (named by jet or joint).
- bool signals are +∞ (true) / −∞ (false): ``flag > 0`` has ρ = ±∞, and as the premise of
  ``->`` it excuses exactly the samples where it is false (``(qp_solved > 0) -> ...``).
- Non-finite values (NaN, ±∞ of a non-bool signal) violate every predicate they enter, whatever
  negations surround it (ρ = −∞ there). With ``nonfinite = "error"`` any non-finite value of a
  signal the spec reads makes the spec an error (not measurable).
- Never a pass on nothing: a window with no sample in the run (beyond its end, or empty because
  of the run's T) is an error (not simulated) — or a fail if the run diverged before it; a missing
  Trace row or meta key is an error — unless the Trace meta ``absent_rows`` names the row (the
  controller under test does not output it): then the spec is ``n/a``, and a requirement whose
  every spec is n/a is n/a. A window the run covers in part is judged on the samples it has (as
  the Python figures); the reason says so.
- RMS is not a pointwise property. The figure "RMS <= bound" is the derived signal
  ``running_rms`` at the end of the run: ``always[T_END, T_END] (x_rms <= BOUND)``, exactly the
  Python figure's number. paper.toml adds the pointwise form as an informational spec (ours).

Evaluation: :func:`evaluate` runs both evaluators and cross-checks them (rtamt's ρ must equal
numpy's to 1e-12 relative, or the result is an error); the status comes from the numpy Boolean
semantics and agrees with the sign of ρ. :func:`running_robustness` is the robustness on every
prefix of the run (the value a monitor fed sample by sample has at t_k: an ``always`` not yet
seen is +∞), ending at the offline ρ; :func:`rtamt_online` is rtamt's own online monitor.

An informational spec (``informational = true``) has status ``info`` (its outcome in
``satisfied``) and does not count for its requirement (:func:`requirement_status`); a spec
whose scenarios do not include the trace's is ``n/a``.

API: :func:`load_specs` (path) -> list[:class:`Spec`]; :func:`evaluate` (spec, trace) ->
:class:`SpecResult` (``as_dict()`` is JSON-able); :func:`evaluate_all`;
:func:`running_robustness` (spec, trace) -> (t, ρ) and :func:`running_robustness_all`;
:func:`by_requirement`, :func:`requirement_status`; :func:`numpy_robustness`,
:func:`rtamt_robustness`, :func:`rtamt_online` (each evaluator alone). A bad file raises
:class:`SpecError` naming the file, the line, the requirement and what was expected.
``python -m verification.requirements.stl FILE [TRACE.npz ...]`` checks a file and evaluates it on saved Traces.

For the suite: :func:`requirement_threshold` (a requirement's threshold text, rendered from its
specs), :func:`robustness_summary` (the worst spec of a requirement across runs: the verdicts'
``robustness`` field), :func:`robustness_channels` (the running robustness as MCAP channels
``/robustness/<spec id>``), :meth:`SpecResult.from_dict` (a result back from its JSON form).

Modules: :mod:`.units` (constants, units), :mod:`.formula` (parser, rendering), :mod:`.model`
(the spec file model), :mod:`.loading` (validation with line-named errors), :mod:`.checking` (its
checks of signal expressions and formulas: names, units, windows), :mod:`.signals` (the
run and its derived signals), :mod:`.numpy_eval` and :mod:`.rtamt_eval` (the two evaluators),
:mod:`.results` (evaluation, statuses), :mod:`.running` (each evaluator alone, running series).
"""

from __future__ import annotations

from .command import main
from .loading import load_specs, loads_specs
from .model import Constant, SignalDef, Spec, SpecError, SpecFile
from .results import (
                      SpecResult,
                      by_requirement,
                      evaluate,
                      evaluate_all,
                      requirement_groups,
                      requirement_status,
                      requirement_threshold,
                      robustness_summary,
)
from .running import (
                      numpy_robustness,
                      robustness_channels,
                      rtamt_online,
                      rtamt_robustness,
                      running_robustness,
                      running_robustness_all,
)
from .units import (
                      AGREEMENT_TOL,
                      BOOL,
                      BUILTIN_TIMES,
                      CONSTANT_PACKAGES,
                      FORMAT,
                      META_UNITS,
                      PAPER_SPECS,
                      ROW_UNITS,
                      SPEC_DIR,
                      STATUSES,
                      WINDOW_SLACK,
                      parse_unit,
                      unit_text,
)

__all__ = ["AGREEMENT_TOL", "BOOL", "BUILTIN_TIMES", "CONSTANT_PACKAGES", "FORMAT", "META_UNITS", "PAPER_SPECS",
           "ROW_UNITS", "SPEC_DIR", "STATUSES", "WINDOW_SLACK", "Constant", "SignalDef", "Spec", "SpecError",
           "SpecFile", "SpecResult", "by_requirement", "evaluate", "evaluate_all", "load_specs", "loads_specs",
           "main", "numpy_robustness", "parse_unit", "requirement_groups", "requirement_status",
           "requirement_threshold", "robustness_channels", "robustness_summary", "rtamt_online", "rtamt_robustness",
           "running_robustness", "running_robustness_all", "unit_text"]
