"""Robustness margins: on one imperfection axis, the largest magnitude for which a task still
meets its figures — found by a grid and a bisection, deterministic, with the bracket and the
tolerance stated and an axis whose pass/fail is not monotone reported as such.

The search (:class:`MarginSearch`, no simulation in it; :func:`bisect_margin` drives it with a
plain function):

1. the grid: every value of an integer axis, else ``grid + 1`` equally spaced magnitudes
   0, hi/grid, ..., hi of the bracket [0, hi];
2. the first grid magnitude that fails, g_j: if none fails the axis "holds" over the whole
   bracket (the margin is at least hi); if 0 fails it "fails-at-zero" (no margin);
3. a bisection of [g_{j-1}, g_j] (a pass moves the lower end up, a fail the upper end down)
   until the bracket is at most ``tol`` wide: the margin is its lower end, the largest magnitude
   seen to pass below the first failure, and ``first_fail`` its upper end;
4. any magnitude seen to pass above a failing one makes the result "non-monotone": the margin
   found is then only where it FIRST fails, and every magnitude seen is reported with its verdict.
   An evaluation that raised makes the result "error" (never a margin).

Runs (:class:`MarginJob`, :func:`run_margin_job`, the executor's job function): one closed-loop
run of a task with one imperfection (verification.loops.imperfections), the plant flying the
perturbed robot and the controller the nominal one; its figures (verification.requirements.figures),
the stability of the suite's definition (verification.requirements.campaigns), and per failing
figure when it first failed. :func:`judge` decides whether a run meets a task's figures: those
the same task meets without any imperfection (a figure the controller already misses on the
perfect loop — the momentum-based controller's attitude RMS — cannot be lost; the result says so)
and stability.
"""

from __future__ import annotations

import math
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from verification.loops.imperfections import BY_NAME, FLAMEOUT, loop_config, spec_text

if TYPE_CHECKING:
    from reports.trace import Trace
    from verification.requirements.figures import Figure

#: the paper's figures of each task (verification.requirements.figures) and the requirement each belongs to
TASK_FIGURES = {
    "task1": {"TASK1-COM": "TASK1-COM", "TASK1-ROT-RMS": "TASK-ATTITUDE"},
    "task2": {"TASK2-COM-PEAK": "TASK2-COM", "TASK2-COM-RECOVERY": "TASK2-COM", "TASK2-PITCH-RMS": "TASK-ATTITUDE",
              "TASK2-YAW-RMS": "TASK-ATTITUDE"},
    "task3": {"TASK3-COM": "TASK3-COM", "TASK3-PITCH-RMS": "TASK-ATTITUDE", "TASK3-YAW-RMS": "TASK-ATTITUDE"},
}
#: the health figures of every run and the requirement each belongs to
HEALTH_FIGURES = {"INPUT-U1": "INPUT-BOUNDS", "INPUT-U2": "INPUT-BOUNDS", "INPUT-CLIP": "INPUT-BOUNDS",
                  "INPUT-SAFE": "INPUT-BOUNDS", "THRUST-MAX": "THRUST-LIMITS", "THRUST-MIN": "THRUST-LIMITS",
                  "PLANT-CLIP": "THRUST-LIMITS", "NO-NAN": "THRUST-LIMITS", "QP-OK": "THRUST-LIMITS",
                  "NO-DIVERGENCE": "THRUST-LIMITS"}
STABLE = "STABLE"  # the pseudo-figure "stable" in judge()'s figure sets
#: the figures whose failure is certain as soon as one sample violates them (a bound checked at
#: every sample; RMS figures can recover and are never stopped on)
STOPPABLE = {"task1": ("TASK1-COM",), "task2": ("TASK2-COM-PEAK", "TASK2-COM-RECOVERY"), "task3": ("TASK3-COM",)}
STATUSES = ("margin", "holds", "fails-at-zero", "non-monotone", "error")


# --- the search ----------------------------------------------------------------------------------

@dataclass
class MarginSearch:
    """The margin search on one axis (module docstring): ``hi`` the bracket's upper end (its lower
    end is 0), ``tol`` the bisection's tolerance, ``grid`` the number of grid intervals, or
    ``values`` (an integer axis: the grid, no bisection). Feed it with :meth:`observe` the verdict
    of each magnitude :meth:`pending` asks for, until :attr:`done`; then :meth:`result`."""

    hi: float
    tol: float
    grid: int = 3
    values: tuple | None = None
    seen: dict = field(default_factory=dict)  # magnitude -> (passed True/False/None, info)
    _lo: float | None = None
    _up: float | None = None
    _phase: str = "grid"

    def __post_init__(self) -> None:
        if self.values is None:
            if not (math.isfinite(self.hi) and self.hi > 0):
                raise ValueError(f"MarginSearch: hi = {self.hi!r}; expected a bracket end > 0")
            if not (math.isfinite(self.tol) and self.tol > 0):
                raise ValueError(f"MarginSearch: tol = {self.tol!r}; expected a tolerance > 0")
            if not isinstance(self.grid, int) or self.grid < 1:
                raise ValueError(f"MarginSearch: grid = {self.grid!r}; expected an integer >= 1")
        elif not self.values or sorted(self.values) != list(self.values) or self.values[0] != 0:
            raise ValueError(f"MarginSearch: values = {self.values!r}; expected increasing values from 0")

    @property
    def grid_points(self) -> list[float]:
        if self.values is not None:
            return [float(v) for v in self.values]
        return [self.hi * i / self.grid for i in range(self.grid + 1)]

    @property
    def done(self) -> bool:
        return self._phase == "done"

    def pending(self) -> list[float]:
        """The magnitudes to evaluate next (none seen yet); empty when done."""
        if self._phase == "grid":
            return [x for x in self.grid_points if x not in self.seen]
        if self._phase == "bisect":
            assert self._lo is not None and self._up is not None  # set when the bisection starts
            return [0.5 * (self._lo + self._up)]
        return []

    def observe(self, x: float, passed: bool | None, info: Any = None) -> None:
        """The verdict at magnitude x: True (meets its figures), False, or None (the run raised)."""
        self.seen[float(x)] = (passed, info)
        if passed is None:
            self._phase = "done"
            return
        if self._phase == "grid" and not self.pending():
            verdicts = [self.seen[g][0] for g in self.grid_points]
            fails = [i for i, ok in enumerate(verdicts) if ok is False]
            if not fails or fails[0] == 0 or self.values is not None:
                self._phase = "done"
                return
            j = fails[0]
            self._lo, self._up = self.grid_points[j - 1], self.grid_points[j]
            self._phase = "bisect" if self._up - self._lo > self.tol else "done"
        elif self._phase == "bisect":
            assert self._lo is not None and self._up is not None  # set when the bisection starts
            if passed:
                self._lo = float(x)
            else:
                self._up = float(x)
            if self._up - self._lo <= self.tol:
                self._phase = "done"

    def result(self) -> dict:
        """``status`` (STATUSES), ``margin`` (the largest magnitude seen to pass below the first
        failure; None when 0 fails or on error), ``first_fail`` (the smallest failing magnitude
        above it; None when nothing failed), ``width`` (first_fail − margin), ``passes_above``
        (magnitudes that pass above a failing one: non-monotone), ``samples`` [(magnitude, passed)]
        in increasing magnitude, ``error`` (the info of a run that raised)."""
        samples = sorted((x, ok) for x, (ok, _) in self.seen.items())
        errors = [(x, info) for x, (ok, info) in sorted(self.seen.items()) if ok is None]
        out = {"samples": samples, "margin": None, "first_fail": None, "width": None, "passes_above": [],
               "error": None}
        if errors:
            return dict(out, status="error", error={"magnitude": errors[0][0], "info": errors[0][1]})
        if not self.done:
            return dict(out, status="error", error={"magnitude": None, "info": "the search did not finish"})
        failing = [x for x, ok in samples if ok is False]
        if not failing:
            return dict(out, status="holds", margin=max(x for x, _ in samples))
        first = failing[0]
        below = [x for x, ok in samples if ok and x < first]
        if not below:
            return dict(out, status="fails-at-zero", first_fail=first)
        above = [x for x, ok in samples if ok and x > first]
        return dict(out, status="non-monotone" if above else "margin", margin=max(below), first_fail=first,
                    width=first - max(below), passes_above=above)


def run_searches(searches: dict, evaluate: Callable[[list], list]) -> dict:
    """Drive several searches in lockstep: each round collects every pending (key, magnitude),
    evaluates the distinct ones at once with ``evaluate([(key, x), ...]) -> [(passed, info), ...]``
    (e.g. one executor map) and feeds the verdicts back. Returns {key: search.result()}."""
    while True:
        ask = [(k, x) for k, s in searches.items() if not s.done for x in s.pending()]
        if not ask:
            return {k: s.result() for k, s in searches.items()}
        for (k, x), (ok, info) in zip(ask, evaluate(ask)):
            searches[k].observe(x, ok, info)


def bisect_margin(passes: Callable[[float], bool], hi: float, tol: float, grid: int = 3,
                  values: tuple | None = None) -> dict:
    """:class:`MarginSearch` on a plain function ``passes(magnitude) -> bool`` (an exception counts
    as an error sample, its message the info); returns the result dict."""
    def evaluate(ask):
        out = []
        for _, x in ask:
            try:
                out.append((bool(passes(x)), None))
            except Exception as exc:  # noqa: BLE001 - an error sample, reported in the result
                out.append((None, f"{type(exc).__name__}: {exc}"))
        return out

    return run_searches({0: MarginSearch(hi, tol, grid, values)}, evaluate)[0]


# --- one imperfect run ----------------------------------------------------------------------------

@dataclass(frozen=True)
class MarginJob:
    """One closed-loop run with an imperfection: ``scenario`` (task1..3), ``controller`` kind,
    ``imperfection`` ((axis, magnitude) pairs, sorted; ``flameout`` as (jet, t)), ``duration`` [s]
    (None: the task's full length), ``seed`` of every noise, ``save`` (Trace path, or None),
    ``group`` / ``key`` (what the campaign calls it), ``stop_on``: figures (ids of
    :data:`STOPPABLE`, STABLE) whose failure, once certain, ends the run early (a search needs the
    verdict only; the verdict is the full run's: a bound exceeded once stays exceeded)."""

    scenario: str
    controller: str
    imperfection: tuple = ()
    duration: float | None = None
    seed: int = 0
    save: str | None = None
    group: str = "margin"
    key: str = ""
    stop_on: tuple = ()

    @property
    def spec(self) -> str:
        return spec_text(dict(self.imperfection))


def make_job(scenario: str, controller: str, imperfection: dict[str, Any], duration: float | None = None,
             seed: int = 0, group: str = "margin", key: str = "", save: str | None = None,
             stop_on: Iterable[str] = ()) -> MarginJob:
    """A :class:`MarginJob` with the imperfection in canonical form (sorted, zero magnitudes dropped,
    integer axes as floats of their integer: the same run has the same job)."""
    items: list[tuple[str, tuple[str, float] | float]] = []
    for k, v in sorted(imperfection.items()):
        if k == FLAMEOUT:
            items.append((k, (str(v[0]), float(v[1]))))
        elif float(v) != 0.0:
            ax = BY_NAME[k]
            items.append((k, float(int(round(v))) if ax.values is not None else float(v)))
    stop = tuple(sorted(f for f in stop_on if f in STOPPABLE.get(scenario, ()) or f == STABLE))
    return MarginJob(scenario, controller, tuple(items), duration, seed, save, group, key, stop)


def _stopper(job: MarginJob) -> Callable[[Trace], str | None] | None:
    """The ``stop`` callback of :func:`fly` for ``job.stop_on``: the same comparisons as the
    figures (verification.requirements.figures) and the stability (campaign summaries) make."""
    if not job.stop_on:
        return None
    from controller.paper import COM_ERROR_BOUND, TASK2_COM_PEAK
    from verification.requirements.campaigns import STABLE_COM_MAX, STABLE_ROT_MAX
    from verification.requirements.figures import TASK2_RECOVERY_START

    want = set(job.stop_on)

    def stop(trace: Trace) -> str | None:
        rows = trace.rows
        t = float(rows["t"][-1])
        e = float(np.linalg.norm(np.asarray(rows["com_error"][-1:], dtype=float), axis=1)[0])  # as the figure does
        bad = not math.isfinite(e)
        for fid in ("TASK1-COM", "TASK3-COM"):
            if fid in want and (bad or e >= COM_ERROR_BOUND):
                return f"{fid}: CoM error {1e3 * e:.4g} mm >= {1e3 * COM_ERROR_BOUND:g} mm at t = {t:.2f} s"
        if "TASK2-COM-PEAK" in want and (bad or e > TASK2_COM_PEAK):
            return f"TASK2-COM-PEAK: CoM error {1e3 * e:.4g} mm > {1e3 * TASK2_COM_PEAK:g} mm at t = {t:.2f} s"
        if "TASK2-COM-RECOVERY" in want and t >= TASK2_RECOVERY_START and (bad or e >= COM_ERROR_BOUND):
            return f"TASK2-COM-RECOVERY: CoM error {1e3 * e:.4g} mm >= {1e3 * COM_ERROR_BOUND:g} mm at t = {t:.2f} s"
        if STABLE in want:
            r = float(rows["rot_error"][-1])
            if not math.isfinite(r) or bad or r >= STABLE_ROT_MAX or e >= STABLE_COM_MAX:
                return (f"{STABLE}: left the bounds (rotation error {math.degrees(r):.4g}°, CoM error {e:.3g} m) "
                        f"at t = {t:.2f} s")
            if int(rows["qp_status"][-1]) != 0:
                return f"{STABLE}: QP failure at t = {t:.2f} s"
        return None

    return stop


def replay_command(job: MarginJob) -> str:
    """The command that flies ``job`` again and writes its Trace and MCAP."""
    parts = ["jetcub robustness --replay", f"'{job.spec}'" if job.spec else "''", "--task", job.scenario,
             "--controller", job.controller]
    if job.duration is not None:
        parts += ["--duration", f"{job.duration:g}"]
    if job.seed:
        parts += ["--seed", str(job.seed)]
    return " ".join(parts + ["--out", "out/replay"])


def fly(job: MarginJob, record_links: bool = False, full: bool = False) -> Trace:
    """The Trace of ``job`` (the loop of verification.loops.closed_loop with its imperfection);
    ``full``: fly to the end even where ``job.stop_on`` would stop it (a replay)."""
    from controller.params import ControllerParams
    from controller.references import make_reference
    from verification.loops.closed_loop import run_closed_loop
    from verification.requirements.figures import DURATIONS

    cfg = loop_config(dict(job.imperfection), job.seed)
    duration = DURATIONS[job.scenario] if job.duration is None else job.duration
    return run_closed_loop(cfg.urdf, make_reference(job.scenario), ControllerParams(kind=job.controller), duration,
                           cfg.plant_config, record_links=record_links, controller_urdf=cfg.controller_urdf,
                           interface=cfg.interface, stop=None if full else _stopper(job))


def run_margin_job(job: MarginJob) -> dict:
    """Fly ``job`` and summarise it (:func:`summarize_run`); an exception becomes
    ``{"error", "traceback"}`` with the job's identifying fields (the margins that need it are errors)."""
    head = {"group": job.group, "key": job.key, "scenario": job.scenario, "controller": job.controller,
            "imperfection": job.spec, "duration": job.duration, "seed": job.seed}
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        trace = fly(job)
        out = summarize_run(trace)
        if job.save:
            trace.save(job.save)
            out["trace"] = job.save
    except Exception as exc:  # noqa: BLE001 - the result carries it
        return dict(head, error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    # cpu_s: this process's CPU time for the run (the worker runs one job at a time): what the run
    # costs on an idle core, whatever else shares the machine
    return dict(head, **out, wall_s=time.perf_counter() - t0, cpu_s=time.process_time() - c0,
                replay=replay_command(job))


def summarize_run(trace: Trace) -> dict[str, Any]:
    """A run's figures (id, status, measured, bound, unit, first failure time ``first_t`` [s],
    requirement), stability (the suite's definition, verification.requirements.campaigns),
    ``bounded_until`` [s] (the first time the rotation error reaches 90°, the CoM error 1 m or the
    plant diverges; None: bounded to the end), simulated length."""
    from verification.requirements.campaigns import STABLE_COM_MAX, STABLE_ROT_MAX
    from verification.requirements.figures import scenario_figures

    figs = scenario_figures(trace)
    t = np.asarray(trace["t"], dtype=float)
    rot = np.asarray(trace["rot_error"], dtype=float)
    com = np.linalg.norm(np.asarray(trace["com_error"], dtype=float), axis=1)
    diverged = trace.meta.get("diverged")
    duration = float(trace.meta["duration_s"])
    qp_fail = int(np.sum(np.asarray(trace["qp_status"]) != 0))
    finite = bool(np.all(np.isfinite(rot)) and np.all(np.isfinite(com)))
    complete = diverged is None and qp_fail == 0 and finite and len(t) > 0 and t[-1] >= duration - 1e-9
    out_of_bounds = ~np.isfinite(rot) | ~np.isfinite(com) | (rot >= STABLE_ROT_MAX) | (com >= STABLE_COM_MAX)
    i = np.flatnonzero(out_of_bounds)
    bounded_until = float(t[i[0]]) if i.size else (float(diverged["t"]) if diverged else None)
    stable = bool(complete and not out_of_bounds.any())
    why = "" if stable else ("the plant diverged" if diverged else f"{qp_fail} QP failures" if qp_fail and not i.size
                             else f"left the bounds (rotation error 90°, CoM error 1 m) at t = {bounded_until:.2f} s"
                             if i.size else "incomplete")
    task = TASK_FIGURES.get(trace.meta.get("scenario") or "", {})
    rows = []
    for f in figs:
        rows.append({"id": f.id, "status": f.status, "measured": _num(f.measured), "bound": _num(f.bound),
                     "unit": f.unit, "first_t": _first_t(f, trace) if f.status == "fail" else None,
                     "requirement": task.get(f.id) or HEALTH_FIGURES.get(f.id, f.id)})
    stopped = trace.meta.get("stopped")
    if stopped:
        why = stopped["reason"]
    return {"figures": rows, "stable": stable, "stable_why": why, "bounded_until": bounded_until, "stopped": stopped,
            "simulated_s": float(t[-1]) if len(t) else 0.0, "duration_s": duration, "diverged": diverged,
            "rot_error_max": _num(float(np.max(rot))) if finite and len(t) else None,
            "com_error_max": _num(float(np.max(com))) if finite and len(t) else None}


def _num(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def _first_t(fig: Figure, trace: Trace) -> float | None:
    """When ``fig`` first failed [s]: its first violation for a bound checked per sample; for an
    RMS figure the first time the RMS over its window so far exceeds the bound."""
    from verification.requirements.figures import ATTITUDE_SETTLE, wrapped

    if not fig.id.endswith("-RMS"):
        return float(fig.violations[0][0]) if fig.violations else None
    t = np.asarray(trace["t"], dtype=float)
    if fig.id == "TASK1-ROT-RMS":
        m = t >= ATTITUDE_SETTLE
        err = np.asarray(trace["rot_error"], dtype=float)[m]
    else:
        axis = 1 if "PITCH" in fig.id else 2
        m = np.ones(len(t), dtype=bool)
        err = wrapped(np.asarray(trace["rpy"]) - np.asarray(trace["rpy_ref"]))[:, axis]
    if not err.size:
        return None
    running = np.sqrt(np.cumsum(err**2) / np.arange(1, err.size + 1))
    i = np.flatnonzero(~np.isfinite(running) | (running > fig.bound))
    return float(t[m][i[0]]) if i.size else None


# --- judging a run against a task's figures -------------------------------------------------------

def required_figures(nominal: dict) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """From the perfect loop's run of a task: (the task's figures it meets, which every imperfect
    run must still meet, plus STABLE if it is stable; the task's figures it already misses)."""
    task = TASK_FIGURES[nominal["scenario"]]
    by = {f["id"]: f for f in nominal["figures"]}
    need = tuple(fid for fid in task if by.get(fid, {}).get("status") == "pass")
    missed = tuple(fid for fid in task if fid not in need)
    return need + ((STABLE,) if nominal["stable"] else ()), missed


def judge(result: dict, need: Iterable[str]) -> tuple[bool | None, dict]:
    """Whether a run meets the figures ``need`` (ids, STABLE for stability): (True/False, info) or
    (None, info) when the run raised or a needed figure could not be measured. ``info``: the
    failing figures (id, measured, bound, unit, first_t), the worst ratio measured/bound over the
    needed figures, the replay command."""
    if "error" in result:
        return None, {"error": result["error"], "replay": result.get("replay")}
    by = {f["id"]: f for f in result["figures"]}
    stopped = result.get("stopped")
    if stopped:  # ended early at a certain failure of a needed figure: the rest was not simulated
        fid = stopped["reason"].split(":")[0]
        f = by.get(fid)
        fail = ({k: f[k] for k in ("id", "measured", "bound", "unit", "first_t")} if f is not None and fid != STABLE
                else {"id": STABLE, "why": stopped["reason"].split(": ", 1)[-1]})
        ratios = [by[x]["measured"] / by[x]["bound"] for x in need if x in by and by[x]["measured"] is not None
                  and by[x]["bound"]]
        return False, {"failing": [fail], "ratio": max(ratios) if ratios else None, "ratio_figure": fid,
                       "replay": result.get("replay"), "bounded_until": result.get("bounded_until"),
                       "stopped_at": stopped["t"]}
    failing, worst, worst_id, errors = [], -math.inf, None, []
    for fid in need:
        if fid == STABLE:
            if not result["stable"]:
                failing.append({"id": STABLE, "why": result["stable_why"]})
            continue
        f = by.get(fid)
        if f is None or f["status"] == "error":
            errors.append(fid)
            continue
        if f["status"] == "fail":
            failing.append({k: f[k] for k in ("id", "measured", "bound", "unit", "first_t")})
        if f["measured"] is not None and f["bound"]:
            r = f["measured"] / f["bound"]
            if r > worst:
                worst, worst_id = r, fid
    info = {"failing": failing, "ratio": worst if math.isfinite(worst) else None, "ratio_figure": worst_id,
            "replay": result.get("replay"), "bounded_until": result.get("bounded_until")}
    if errors:
        return None, dict(info, error=f"figures {errors} could not be measured")
    return not failing, info


def failing_text(info: dict[str, Any], unit_scale: object = None) -> str:
    """One line naming what failed: 'TASK1-COM 71.2 mm > 60 mm (from t = 5.2 s)' or 'unstable: ...'."""
    parts = []
    for f in info.get("failing", []):
        if f["id"] == STABLE:
            parts.append(f"unstable ({f['why']})")
            continue
        parts.append(f"{f['id']} {figure_value(f['measured'], f['unit'])} > {figure_value(f['bound'], f['unit'])}"
                     + (f" (from t = {f['first_t']:.2f} s)" if f.get("first_t") is not None else ""))
    return "; ".join(parts) if parts else (info.get("error") or "")


def figure_value(x: float | None, unit: str) -> str:
    """A figure's value in the unit people read: mm for m, degrees for rad."""
    if x is None:
        return "n/a"
    if unit == "m":
        return f"{1e3 * x:.3g} mm"
    if unit == "rad":
        return f"{math.degrees(x):.3g}°"
    return f"{x:.3g} {unit}"


__all__ = ["HEALTH_FIGURES", "STABLE", "STATUSES", "TASK_FIGURES", "MarginJob", "MarginSearch", "bisect_margin",
           "failing_text", "figure_value", "fly", "judge", "make_job", "replay_command", "required_figures",
           "run_margin_job", "run_searches", "summarize_run"]
