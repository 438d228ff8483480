"""Closed loop in one process (DART 1 kHz + controller 100 Hz): controller step latency p50/p99
and the closed-loop real-time factor, for both controllers, on the first 5 s of Task 1 (start
trim and set-up included in the wall time; the trace recorded without link poses, as the
verification runs do).

The two controllers are run ``--repeats`` times, interleaved (task, momentum, task, ...), so a
slow phase of a shared machine hits both; the real-time factor is given as median [min, max]
over the repeats, the step latencies pooled over them. ``--profile`` adds a cProfile of the
task-based controller step (3 s of Task 1), per control step, top entries by own time.

Where the step's time went (``--profile``: cProfile, 3 s of Task 1, task-based, per control step,
in the loop, this shared 2-core machine), at the start of the speed work and after it:

    before: FlightController.step 1.35 ms under cProfile (p50 0.98 ms without): step's own lines
            0.21 ms, RobotModel.evaluate 0.28 ms (0.12 own; six _to_mixed_columns 46 µs, np.cross
            59 µs), DenseQP._solve_once 0.32 ms (OSQP update_data_mat 60 µs, solve 46 µs, the osqp
            wrapper's update 106 µs incl. those), 2 lyapunov 0.10 ms, 4 np.linalg.inv 61 µs, eigh
            38 µs, _check 56 µs, np.any/np.all wrappers 50 µs, np.eye 26 µs, 14 skew 27 µs.
    after:  0.75 ms under cProfile (p50 0.55 ms without): evaluate 0.16 ms (0.11 own, pinocchio
            included), _solve_once 0.24 ms (OSQP update_data_mat 58 µs + solve 46 µs +
            update_data_vec 8 µs; the rest the pre-conditioning), 78 ndarray.dot 50 µs,
            _task_based_terms 78 µs, step's own lines 41 µs, the rest ~20 small helpers.
    The momentum-based step: p50 0.71 ms before, 0.40 ms after (OSQP 0.146 -> 0.096 ms: no
    wrapper, and no update_rho when the rho carried over is OSQP's current one).

Run: ``.venv/bin/python benchmarks/bench_closed_loop.py [--duration S] [--repeats N] [--profile] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info, machine_line, write_json_atomic  # noqa: E402

from controller import laws  # noqa: E402
from controller.params import ControllerParams  # noqa: E402
from controller.references import make_reference  # noqa: E402
from verification.loops.closed_loop import run_closed_loop  # noqa: E402
from verification.robot.urdf import urdf_path  # noqa: E402

KINDS = ("task-based", "momentum-based")
START = np.array([0.0, 0.0, 5.0])  # [m]


def timed_run(urdf, kind: str, duration: float) -> tuple[float, np.ndarray, np.ndarray]:
    """(wall time [s], controller step latencies [s], OSQP wall times [s]) of one closed-loop run."""
    step, lat = laws.FlightController.step, []

    def timed(self, *a):
        t0 = time.perf_counter()
        out = step(self, *a)
        lat.append(time.perf_counter() - t0)
        return out

    laws.FlightController.step = timed
    try:
        t0 = time.perf_counter()
        trace = run_closed_loop(urdf, make_reference("task1"), ControllerParams(kind=kind), duration,
                                record_links=False)  # the verification loop's configuration for FIG2/STABLE runs
        wall = time.perf_counter() - t0
    finally:
        laws.FlightController.step = step
    return wall, np.array(lat), np.asarray(trace["qp_solve_time_s"])


def step_profile(urdf, duration: float = 3.0, top: int = 20) -> str:
    """cProfile of FlightController.step over ``duration`` s of Task 1 (task-based): the top
    entries by own time, in µs per control step."""
    prof, step = cProfile.Profile(), laws.FlightController.step

    def profiled(self, *a):
        return prof.runcall(step, self, *a)

    laws.FlightController.step = profiled
    try:
        run_closed_loop(urdf, make_reference("task1"), ControllerParams(), duration, record_links=False)
    finally:
        laws.FlightController.step = step
    stats = pstats.Stats(prof, stream=io.StringIO())
    n_steps = int(round(duration / ControllerParams().period)) + 1
    rows = sorted(stats.stats.items(), key=lambda kv: -kv[1][2])[:top]
    lines = [f"cProfile of FlightController.step, {duration:g} s of Task 1 (task-based), per control step "
             f"(cProfile's own overhead included):",
             f"  {'own µs':>8} {'total µs':>9} {'calls':>6}  function"]
    for (file, line, name), (_cc, nc, tt, ct, _) in rows:
        where = f"{Path(file).name}:{line}({name})" if line else name
        lines.append(f"  {1e6 * tt / n_steps:8.1f} {1e6 * ct / n_steps:9.1f} {nc / n_steps:6.1f}  {where}")
    total = next((v[3] for k, v in stats.stats.items() if k[2] == "step" and k[0].endswith("laws.py")), 0.0)
    lines.append(f"  FlightController.step total under cProfile: {1e3 * total / n_steps:.3f} ms per step")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3, help="interleaved repetitions per controller (default 3)")
    ap.add_argument("--profile", action="store_true", help="also print a cProfile of the controller step")
    ap.add_argument("--json")
    args = ap.parse_args()
    info = machine_info()
    print(machine_line(info))
    urdf = urdf_path()
    runs = {kind: [] for kind in KINDS}
    for _ in range(max(args.repeats, 1)):
        for kind in KINDS:
            runs[kind].append(timed_run(urdf, kind, args.duration))
    results = {}
    for kind in KINDS:
        rtf = np.array([args.duration / wall for wall, _, _ in runs[kind]])
        lat_ms = 1e3 * np.concatenate([lat for _, lat, _ in runs[kind]])
        qp_ms = 1e3 * np.concatenate([qp for _, _, qp in runs[kind]])
        results[kind] = r = dict(
            rtf=float(np.median(rtf)), rtf_min=float(rtf.min()), rtf_max=float(rtf.max()), rtf_runs=rtf.tolist(),
            step_p50_ms=float(np.percentile(lat_ms, 50)), step_p99_ms=float(np.percentile(lat_ms, 99)),
            qp_p50_ms=float(np.percentile(qp_ms, 50)), qp_p99_ms=float(np.percentile(qp_ms, 99)),
            repeats=len(rtf))
        print(f"{kind:<15} closed loop {r['rtf']:5.2f}x real time [{r['rtf_min']:.2f}, {r['rtf_max']:.2f}] | "
              f"controller step p50 {r['step_p50_ms']:.3f} ms, p99 {r['step_p99_ms']:.3f} ms | "
              f"OSQP p50 {r['qp_p50_ms']:.3f} ms, p99 {r['qp_p99_ms']:.3f} ms")
    payload = {"machine": info, "duration_s": args.duration, "results": results}
    if args.profile:
        text = step_profile(urdf)
        print(text)
        payload["profile"] = text
    if args.json:
        write_json_atomic(args.json, payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
