"""REFERENCES: the references flown are the paper's (Sec. IV B-D), measured from the Traces'
reference rows (``rpy_ref``, ``I_v_G_ref``: what the controller was given at each control step —
with the controller FMU in the loop, what the FMU's own built-in reference produced) against the
printed values in :mod:`controller.paper`. Nothing here evaluates controller.references: a
reference that is not the paper's is caught however it came about.

What is measured (``t`` the control instants; our start-up ramp, controller.references.RAMP_DURATION,
excluded where the paper's signal is defined without it):

- Task 1 (Sec. IV C): roll and pitch amplitude 15° and frequency 0.25 Hz after the ramp; yaw rate
  1 rad/s after the ramp.
- Task 2 (Sec. IV D): 30 km/h and pitch −60° while cruising; the stop from 30 km/h to rest takes
  5 s; the pitch is zero after it; the yaw turns by 90° starting 2 s after the stop.
- Task 3 (Sec. IV D): 30 km/h throughout, pitch −60° throughout, heading (the direction of the CoM
  velocity) from +x to +y, i.e. a 90° turn, taking 5 s; yaw equal to the heading throughout.
- Chirp (Sec. IV B): on roll, pitch and yaw, amplitude 7.5° after the ramp and instantaneous
  frequency f0 + k t (from successive zero crossings: half a period between two, the mean
  frequency over a half period of a linear chirp is its value at the midpoint — exact).

Tolerances (ours, from what the rows can resolve):
- VALUE_TOL: a value the reference holds (an angle [rad], a speed relative to 30 km/h) within
  1e-9 — the rows are doubles computed from the printed constants, rounding is ~1e-15;
- a transition starts/ends where the signal leaves/reaches its held value by more than DETECT
  (1e-12, above rounding, below the 7th-order smoothstep's first sample ~6e-10); a duration or a
  delay is then resolved to one control period, and TIME_PERIODS = 2 periods are allowed;
- an amplitude sampled at the control rate can only be under-read, by at most the factor
  cos(π f Δt) (the nearest sample to a peak is within Δt/2 of it): the bound allowed below;
- FREQUENCY_REL: the zero crossings are interpolated linearly between samples; for these signals
  that places them within Δt² k / (8 f) of the truth (~1e-6 s), i.e. a frequency error below 5e-6
  relative; 1e-4 is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from controller.paper import (
    CHIRP_AMPLITUDE,
    CHIRP_F0,
    CHIRP_K,
    FLIGHT_PITCH,
    FLIGHT_SPEED,
    MANOEUVRE_DURATION,
    TASK1_AMPLITUDE,
    TASK1_FREQUENCY,
    TASK1_YAW_RATE,
    TASK2_YAW_CHANGE,
    TASK2_YAW_DELAY,
    TASK3_TURN,
)
from controller.references import RAMP_DURATION

if TYPE_CHECKING:
    from reports.trace import Trace
    from verification.requirements.registry import Verdict

RID = "REFERENCES"
VALUE_TOL = 1e-9
DETECT = 1e-12
TIME_PERIODS = 2
FREQUENCY_REL = 1e-4
ROWS = ("t", "rpy_ref", "I_v_G_ref")
_DEG = math.degrees


class _Checks:
    """The properties of one scenario: name, measured, expected, ok; the failed ones become
    violations (scenario, property, measured, expected)."""

    def __init__(self, scenario: str):
        self.scenario = scenario
        self.items: list[dict] = []
        self.text: list[str] = []

    def add(self, prop: str, measured: float | None, expected: float, ok: bool) -> bool:
        self.items.append({"property": prop, "measured": measured, "expected": expected, "ok": bool(ok)})
        return ok

    @property
    def failed(self) -> list[dict]:
        return [i for i in self.items if not i["ok"]]


def _period(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if t.size > 1 else math.nan


def zero_crossings(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Times where ``x`` changes sign, linearly interpolated between samples (a sample exactly 0
    between opposite signs counts once, at its time)."""
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    out = []
    for i in np.flatnonzero(x[:-1] * x[1:] < 0):
        out.append(t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i]))
    for i in np.flatnonzero(x == 0.0):
        if 0 < i < x.size - 1 and x[i - 1] * x[i + 1] < 0:
            out.append(t[i])
    return np.sort(np.array(out, dtype=float))


def _amplitude(c: _Checks, what: str, t: np.ndarray, x: np.ndarray, amplitude: float, f_max: float) -> None:
    dt = _period(t)
    a = float(np.max(np.abs(x))) if x.size else math.nan
    lo = amplitude * math.cos(math.pi * f_max * dt) - VALUE_TOL
    ok = c.add(f"{what} amplitude [deg]", _DEG(a), _DEG(amplitude), lo <= a <= amplitude + VALUE_TOL)
    c.text.append(f"{what} amplitude {_DEG(a):.6g}°" + ("" if ok else f" (expected {_DEG(amplitude):g}°)"))


def _frequency(c: _Checks, what: str, t: np.ndarray, x: np.ndarray, f0: float, k: float = 0.0) -> None:
    """Instantaneous frequency from successive zero crossings against f0 + k t."""
    z = zero_crossings(t, x)
    if z.size < 2:
        c.add(f"{what} frequency [Hz]", None, f0, False)
        c.text.append(f"{what}: {z.size} zero crossing(s) in {t[-1] - t[0]:.3g} s, no oscillation at "
                      f"{f0:g}{' + k t' if k else ''} Hz")
        return
    half = np.diff(z)
    f_meas = 1.0 / (2.0 * half)
    f_want = f0 + k * 0.5 * (z[1:] + z[:-1])
    rel = np.abs(f_meas / f_want - 1.0)
    worst = int(np.argmax(rel))
    ok = c.add(f"{what} frequency [Hz]", float(f_meas[worst]), float(f_want[worst]), float(rel.max()) <= FREQUENCY_REL)
    if k:
        c.text.append(f"{what} frequency f0 + k t within {rel.max():.2g} relative over {z.size} zero crossings"
                      + ("" if ok else f" (at t = {0.5 * (z[worst] + z[worst + 1]):.2f} s {f_meas[worst]:.4g} Hz, "
                                       f"expected {f_want[worst]:.4g} Hz)"))
    else:
        c.text.append(f"{what} frequency {np.mean(f_meas):.6g} Hz" + ("" if ok else f" (expected {f0:g} Hz)"))


def _held(c: _Checks, what: str, x: np.ndarray, value: float, unit_scale=_DEG, unit: str = "°") -> bool:
    dev = float(np.max(np.abs(x - value))) if x.size else math.nan
    ok = c.add(what, unit_scale(float(x[np.argmax(np.abs(x - value))])) if x.size else None, unit_scale(value),
               dev <= VALUE_TOL)
    return ok


def _leaves(x: np.ndarray, start_value: float) -> int | None:
    """Index of the last sample still at ``start_value`` before ``x`` first leaves it (by > DETECT)."""
    away = np.flatnonzero(np.abs(x - start_value) > DETECT * max(1.0, abs(start_value)))
    return None if away.size == 0 else int(away[0]) - 1


def _settles(x: np.ndarray, end_value: float) -> int | None:
    """Index of the first sample from which ``x`` stays at ``end_value`` (within DETECT)."""
    off = np.flatnonzero(np.abs(x - end_value) > DETECT * max(1.0, abs(end_value)))
    if off.size == 0:
        return 0
    return None if off[-1] == x.size - 1 else int(off[-1]) + 1


def _duration(c: _Checks, what: str, t: np.ndarray, i0: int | None, i1: int | None, expected: float) -> float | None:
    dt = _period(t)
    if i0 is None or i1 is None or i1 <= i0:
        c.add(f"{what} [s]", None, expected, False)
        c.text.append(f"{what}: no complete transition in the run")
        return None
    d = float(t[i1] - t[i0])
    ok = c.add(f"{what} [s]", d, expected, abs(d - expected) <= TIME_PERIODS * dt + 1e-9)
    c.text.append(f"{what} {d:.3g} s" + ("" if ok else f" (expected {expected:g} s)"))
    return d


def check_task1(tr: Trace) -> _Checks:
    c = _Checks("task1")
    t = np.asarray(tr["t"], dtype=float)
    rpy = np.asarray(tr["rpy_ref"], dtype=float)
    m = t >= RAMP_DURATION
    if m.sum() < 3:
        raise ValueError(f"task1: no samples after the {RAMP_DURATION:g} s ramp")
    for i, what in ((0, "roll"), (1, "pitch")):
        x = rpy[m, i] - rpy[0, i]
        _amplitude(c, what, t[m], x, TASK1_AMPLITUDE, TASK1_FREQUENCY)
        _frequency(c, what, t[m], x, TASK1_FREQUENCY)
    yaw = np.unwrap(rpy[m, 2])
    rates = np.diff(yaw) / np.diff(t[m])
    worst = float(rates[np.argmax(np.abs(rates - TASK1_YAW_RATE))])
    ok = c.add("yaw rate [rad/s]", worst, TASK1_YAW_RATE, abs(worst - TASK1_YAW_RATE) <= VALUE_TOL)
    c.text.append(f"yaw rate {worst:.6g} rad/s" + ("" if ok else f" (expected {TASK1_YAW_RATE:g} rad/s)"))
    return c


def check_task2(tr: Trace) -> _Checks:
    c = _Checks("task2")
    t = np.asarray(tr["t"], dtype=float)
    rpy = np.asarray(tr["rpy_ref"], dtype=float)
    v = np.linalg.norm(np.asarray(tr["I_v_G_ref"], dtype=float), axis=1)
    ok = c.add("cruise speed [km/h]", 3.6 * v[0], 3.6 * FLIGHT_SPEED, abs(v[0] / FLIGHT_SPEED - 1.0) <= VALUE_TOL)
    c.text.append(f"cruise {3.6 * v[0]:.6g} km/h" + ("" if ok else f" (expected {3.6 * FLIGHT_SPEED:g} km/h)"))
    i0 = _leaves(v / FLIGHT_SPEED, v[0] / FLIGHT_SPEED)
    i1 = _settles(v / FLIGHT_SPEED, 0.0)
    if i0 is not None:
        ok = _held(c, "pitch while cruising [deg]", rpy[: i0 + 1, 1], FLIGHT_PITCH)
        c.text.append(f"pitch {_DEG(rpy[0, 1]):.6g}° while cruising" + ("" if ok else f" (expected "
                                                                                      f"{_DEG(FLIGHT_PITCH):g}°)"))
    _duration(c, "stop from 30 km/h to rest", t, i0, i1, MANOEUVRE_DURATION)
    if i1 is not None:
        ok = _held(c, "pitch after the stop [deg]", rpy[i1:, 1], 0.0)
        c.text.append("pitch 0° after the stop" if ok else
                      f"pitch {_DEG(float(np.max(np.abs(rpy[i1:, 1])))):.3g}° after the stop (expected 0°)")
    yaw = np.unwrap(rpy[:, 2])
    change = float(yaw[-1] - yaw[0])
    ok = c.add("yaw change [deg]", _DEG(change), _DEG(TASK2_YAW_CHANGE), abs(change - TASK2_YAW_CHANGE) <= VALUE_TOL)
    c.text.append(f"yaw turn {_DEG(change):+.6g}°" + ("" if ok else f" (expected {_DEG(TASK2_YAW_CHANGE):+g}°)"))
    iy = _leaves(yaw, yaw[0])
    if i1 is not None and iy is not None:
        d = float(t[iy] - t[i1])
        ok = c.add("yaw turn start after the stop [s]", d, TASK2_YAW_DELAY,
                   abs(d - TASK2_YAW_DELAY) <= TIME_PERIODS * _period(t) + 1e-9)
        c.text.append(f"starting {d:.3g} s after the stop" + ("" if ok else f" (expected {TASK2_YAW_DELAY:g} s)"))
    else:
        c.add("yaw turn start after the stop [s]", None, TASK2_YAW_DELAY, False)
        c.text.append("no yaw turn after a completed stop")
    return c


def check_task3(tr: Trace) -> _Checks:
    c = _Checks("task3")
    t = np.asarray(tr["t"], dtype=float)
    rpy = np.asarray(tr["rpy_ref"], dtype=float)
    vel = np.asarray(tr["I_v_G_ref"], dtype=float)
    v = np.linalg.norm(vel, axis=1)
    dev = float(np.max(np.abs(v / FLIGHT_SPEED - 1.0)))
    ok = c.add("speed throughout [km/h]", 3.6 * float(v[np.argmax(np.abs(v - FLIGHT_SPEED))]), 3.6 * FLIGHT_SPEED,
               dev <= VALUE_TOL)
    c.text.append(f"{3.6 * FLIGHT_SPEED:g} km/h throughout" if ok else
                  f"speed {3.6 * v.min():.4g}-{3.6 * v.max():.4g} km/h "
                  f"(expected {3.6 * FLIGHT_SPEED:g} km/h throughout)")
    ok = _held(c, "pitch throughout [deg]", rpy[:, 1], FLIGHT_PITCH)
    c.text.append(f"pitch {_DEG(FLIGHT_PITCH):g}° throughout" if ok else
                  f"pitch {_DEG(rpy[:, 1].min()):.4g}..{_DEG(rpy[:, 1].max()):.4g}° (expected {_DEG(FLIGHT_PITCH):g}°)")
    heading = np.unwrap(np.arctan2(vel[:, 1], vel[:, 0]))
    ok0 = c.add("initial heading [deg]", _DEG(heading[0]), 0.0, abs(heading[0]) <= VALUE_TOL)
    ok1 = c.add("turn [deg]", _DEG(heading[-1] - heading[0]), _DEG(TASK3_TURN),
                abs(heading[-1] - heading[0] - TASK3_TURN) <= VALUE_TOL)
    c.text.append(f"heading {_DEG(heading[0]):+.3g}° -> {_DEG(heading[-1]):+.6g}°"
                  + ("" if ok0 and ok1 else f" (expected 0° -> {_DEG(TASK3_TURN):+g}°)"))
    _duration(c, "turn", t, _leaves(heading, heading[0]), _settles(heading, heading[-1]), MANOEUVRE_DURATION)
    yaw_err = (rpy[:, 2] - heading + math.pi) % (2 * math.pi) - math.pi
    ok = c.add("yaw minus heading [deg]", _DEG(float(np.max(np.abs(yaw_err)))), 0.0,
               float(np.max(np.abs(yaw_err))) <= VALUE_TOL)
    c.text.append(f"yaw = heading (max difference {_DEG(float(np.max(np.abs(yaw_err)))):.2g}°)")
    return c


def check_chirp(tr: Trace) -> _Checks:
    c = _Checks("chirp")
    t = np.asarray(tr["t"], dtype=float)
    rpy = np.asarray(tr["rpy_ref"], dtype=float)
    m = t >= RAMP_DURATION
    if m.sum() < 3:
        raise ValueError(f"chirp: no samples after the {RAMP_DURATION:g} s ramp")
    f_max = CHIRP_F0 + CHIRP_K * float(t[-1])
    for i, what in enumerate(("roll", "pitch", "yaw")):
        x = rpy[m, i] - rpy[0, i]
        _amplitude(c, what, t[m], x, CHIRP_AMPLITUDE, f_max)
        _frequency(c, what, t[m], x, CHIRP_F0, CHIRP_K)
    return c


CHECKS = {"task1": check_task1, "task2": check_task2, "task3": check_task3, "chirp": check_chirp}


def check_references(traces: dict[str, Trace], evidence: dict | None = None,
                     scenarios: Sequence[str] = tuple(CHECKS)) -> Verdict:
    """REFERENCES over the ``traces`` {scenario: Trace} of the ``scenarios`` (every one required:
    a missing Trace or rows is an error)."""
    from verification.requirements.registry import MAX_LISTED, Verdict, error

    evidence = evidence or {}
    missing = [s for s in scenarios if s not in traces]
    if missing:
        return error(RID, f"no Trace of {', '.join(missing)}")
    for s in scenarios:
        lack = [r for r in ROWS if r not in traces[s].rows]
        if lack:
            return error(RID, f"the {s} Trace has no rows {lack}")
        if len(traces[s]["t"]) < 3:
            return error(RID, f"the {s} Trace has fewer than 3 samples")
        t_end, planned = float(traces[s]["t"][-1]), traces[s].meta.get("duration_s")
        if planned is not None and t_end < float(planned) - 1e-9:  # the run stopped early (diverged)
            return error(RID, f"the {s} run ended at t = {t_end:.2f} s, before its {float(planned):g} s: the "
                              "reference rows end there, the reference cannot be measured")
    results = [CHECKS[s](traces[s]) for s in scenarios]
    viol = [(c.scenario, i["property"], i["measured"], i["expected"]) for c in results for i in c.failed]
    measured = "; ".join(f"{c.scenario}: " + ", ".join(c.text) for c in results)
    return Verdict(RID, "pass" if not viol else "fail", measured, float(len(viol)), viol[:MAX_LISTED], len(viol),
                   sorted({p for s in scenarios for p in evidence.get(s, [])}),
                   {c.scenario: c.items for c in results})


def verify_references(traces: dict[str, Trace], evidence: dict, results: list[dict], out: str | Path) -> Verdict:
    """REFERENCES in ``jetcub verify``: the task Traces and the chirp Trace the campaign saved (the
    first task-based FIG2 run, ``traces/chirp.npz``); a missing one is an error."""
    from reports.trace import Trace

    traces = dict(traces)
    evidence = dict(evidence)
    chirp = next((r for r in results if r.get("group") == "fig2" and r.get("trace") and "error" not in r), None)
    if chirp is not None:
        traces["chirp"] = Trace.load(chirp["trace"])
        try:
            evidence["chirp"] = [str(Path(chirp["trace"]).relative_to(out))]
        except ValueError:
            evidence["chirp"] = [str(chirp["trace"])]
    return check_references(traces, evidence)
