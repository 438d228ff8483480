"""Per-call cost of the pinocchio model quantities used by the controller.

What is measured (microseconds per call, every call timed on its own with time.perf_counter):

* ``RobotModel.evaluate(I_p_B, I_R_B, s, nu, T)``: every quantity at one state (A, J_h, J_r,
  Lambda, G_I_Ilock, ...), conversions included;
* the derived ``Kinematics`` properties ``J_w_s`` (a 3x3 solve), ``Jbar_w_s`` and ``G_B_Ilock``,
  each on its own, on already evaluated states;
* ``RobotModel.G_B_J_h_w_s(s)``: J̄_ω^s(s) alone (one ccrba), what the posture feed-forward
  evaluates three times per step while s_r moves (it used to call the full ``evaluate``);
* for reference, the raw pinocchio calls ``ccrba(model, data, q, v)``,
  ``computeJointJacobians(model, data, q)`` and ``crba(model, data, q)``.

States: a fixed-seed set of random states near the home posture (s = home + 0.1 N(0, 1), clipped
to the joint limits), uniformly random base rotations, nu = 0.3 N(0, 1), T = [70, 70, 126, 126] N;
the calls cycle through the set. Each callable is warmed up first, then timed in several repeats
of >= 2000 calls with the garbage collector off, the repeats interleaved round-robin over the
callables (so a slow phase of a noisy machine is shared); the table gives median, p99 and min
over all timed calls. The timer's own cost (an empty timed call) is printed for reference.

Run from the repository root::

    .venv/bin/python benchmarks/bench_model.py [--repeats 5] [--calls 2000] [--json out/bench_model.json]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import gc
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from controller.model import RobotModel  # noqa: E402
from verification.robot.urdf import urdf_path  # noqa: E402

SEED = 20240611
N_STATES = 100
WARMUP_CALLS = 200
T_TRIM = np.array([70.0, 70.0, 126.0, 126.0])  # [N]


from _common import _git_commit, machine_info, machine_line, write_json_atomic  # noqa: E402


# --- states -------------------------------------------------------------------------------------
def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniformly distributed rotation matrix (normalized Gaussian quaternion)."""
    w, x, y, z = rng.standard_normal(4)
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def make_states(model: RobotModel, rng: np.random.Generator, count: int) -> list[tuple]:
    if T_TRIM.shape != (model.m,):
        raise RuntimeError(f"bench_model: the model has {model.m} jets; T = {T_TRIM.tolist()} expects 4")
    states = []
    for _ in range(count):
        I_p_B = rng.uniform(-1.0, 1.0, 3) + np.array([0.0, 0.0, 5.0])
        I_R_B = random_rotation(rng)
        s = np.clip(model.home + 0.1 * rng.standard_normal(model.n), model.s_lower, model.s_upper)
        nu = 0.3 * rng.standard_normal(6 + model.n)
        states.append((I_p_B, I_R_B, s, nu, T_TRIM.copy()))
    return states


# --- timing -------------------------------------------------------------------------------------
def warm_up(fn: Callable[[object], object], args: Sequence[object]) -> None:
    for i in range(WARMUP_CALLS):
        fn(args[i % len(args)])


def time_calls(fn: Callable[[object], object], args: Sequence[object], calls: int) -> np.ndarray:
    """Per-call wall times [s] of fn(args[i % len(args)]) for i < calls, gc off."""
    clock = time.perf_counter
    out = np.empty(calls)
    k = len(args)
    gc.disable()
    try:
        for i in range(calls):
            a = args[i % k]
            t0 = clock()
            fn(a)
            out[i] = clock() - t0
    finally:
        gc.enable()
    return out


def summarize(times: np.ndarray) -> dict:
    us = times * 1e6
    return {
        "calls": int(us.size),
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "min_us": float(us.min()),
        "mean_us": float(us.mean()),
        "median_us_per_repeat": [float(x) for x in np.median(us, axis=1)],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats per callable (default 5)")
    ap.add_argument("--calls", type=int, default=2000, help="timed calls per repeat, >= 2000 (default 2000)")
    ap.add_argument("--json", metavar="FILE", help="also write the results to FILE (JSON, atomic)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats = {args.repeats}; expected an integer >= 1")
    if args.calls < 2000:
        ap.error(f"--calls = {args.calls}; expected an integer >= 2000")

    t_start = time.perf_counter()
    urdf = urdf_path()
    model = RobotModel(urdf)
    rng = np.random.default_rng(SEED)
    states = make_states(model, rng, N_STATES)
    kins = [model.evaluate(*st) for st in states]
    qv = [(model.q_pin(st[0], st[1], st[2]), model.v_pin(st[1], st[3])) for st in states]
    M, D = model.model, model.data

    cases: list[tuple[str, str, Callable, Sequence]] = [
        ("evaluate", "model.evaluate(I_p_B, I_R_B, s, nu, T)", lambda st: model.evaluate(*st), states),
        ("J_w_s", "k.J_w_s", lambda k: k.J_w_s, kins),
        ("Jbar_w_s", "k.Jbar_w_s", lambda k: k.Jbar_w_s, kins),
        ("G_B_Ilock", "k.G_B_Ilock", lambda k: k.G_B_Ilock, kins),
        ("G_B_J_h_w_s", "model.G_B_J_h_w_s(s) (J_h-only, posture feed-forward)",
         lambda st: model.G_B_J_h_w_s(st[2]), states),
        ("pin.ccrba", "pin.ccrba(model, data, q, v)", lambda a: pin.ccrba(M, D, a[0], a[1]), qv),
        ("pin.computeJointJacobians", "pin.computeJointJacobians(model, data, q)",
         lambda a: pin.computeJointJacobians(M, D, a[0]), qv),
        ("pin.crba", "pin.crba(model, data, q)", lambda a: pin.crba(M, D, a[0]), qv),
        ("timer_overhead", "(empty call: timer + lambda overhead)", lambda a: None, qv),
    ]
    for _key, _label, fn, fargs in cases:
        warm_up(fn, fargs)
    # repeat-major (round-robin over the cases) so slow phases of a noisy machine hit every case
    samples: dict[str, list[np.ndarray]] = {key: [] for key, *_ in cases}
    for _ in range(args.repeats):
        for key, _label, fn, fargs in cases:
            samples[key].append(time_calls(fn, fargs, args.calls))
    results = {key: summarize(np.vstack(rows)) for key, rows in samples.items()}
    total = time.perf_counter() - t_start
    info = machine_info()

    print(f"bench_model: pinocchio model quantities, {args.repeats} x {args.calls} timed calls each "
          f"after {WARMUP_CALLS} warm-up calls")
    print(machine_line(info))
    print(f"model: {model.n} joints, {model.m} jets, pinocchio nq = {M.nq}, nv = {M.nv}, "
          f"{M.njoints} joints incl. universe, mass {model.mass:.2f} kg; "
          f"{N_STATES} random states (seed {SEED})")
    print()
    w = max(len(c[1]) for c in cases)
    print(f"  {'call':<{w}} {'median':>9} {'p99':>9} {'min':>9} {'mean':>9}   [us per call]")
    for key, label, _fn, _a in cases:
        if key == "pin.ccrba":
            print("  -- raw pinocchio, for reference --")
        if key == "timer_overhead":
            print("  --")
        r = results[key]
        print(f"  {label:<{w}} {r['median_us']:>9.2f} {r['p99_us']:>9.2f} {r['min_us']:>9.2f} {r['mean_us']:>9.2f}")
    print()
    ev = results["evaluate"]["median_us"]
    print(f"  evaluate at the 100 Hz control rate: {ev * 100 / 1e6 * 100:.2f} % of one core")
    print(f"total benchmark time: {total:.1f} s")

    if args.json:
        payload = {
            "benchmark": "bench_model",
            "timestamp_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "git_commit": _git_commit(),
            "machine": info,
            "config": {
                "repeats": args.repeats, "calls_per_repeat": args.calls, "warmup_calls": WARMUP_CALLS,
                "seed": SEED, "n_states": N_STATES, "s": "home + 0.1*N(0,1), clipped to limits",
                "I_R_B": "uniform random", "nu": "0.3*N(0,1)", "T_N": T_TRIM.tolist(),
                "timer": "time.perf_counter, each call timed individually",
                "n_joints": model.n, "m_jets": model.m, "nq": M.nq, "nv": M.nv,
            },
            "labels": {key: label for key, label, _f, _a in cases},
            "results": results,
            "total_wall_s": total,
        }
        write_json_atomic(args.json, payload)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
