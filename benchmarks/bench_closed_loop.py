"""Closed loop in one process (DART 1 kHz + controller 100 Hz): controller step latency p50/p99
and the closed-loop real-time factor, for both controllers, on the first 5 s of Task 1 (start trim and set-up included in the wall time).

Run: ``.venv/bin/python benchmarks/bench_closed_loop.py [--duration S] [--json FILE]``.
"""

from __future__ import annotations

import argparse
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
from verification.closed_loop import run_closed_loop  # noqa: E402
from verification.robot_model import urdf_path  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--json")
    args = ap.parse_args()
    info = machine_info()
    print(machine_line(info))
    urdf = urdf_path()
    results = {}
    step = laws.FlightController.step
    for kind in ("task-based", "momentum-based"):
        lat = []

        def timed(self, *a, _lat=lat):
            t0 = time.perf_counter()
            out = step(self, *a)
            _lat.append(time.perf_counter() - t0)
            return out

        laws.FlightController.step = timed
        t0 = time.perf_counter()
        trace = run_closed_loop(urdf, make_reference("task1", np.array([0.0, 0.0, 5.0])), ControllerParams(kind=kind), args.duration,
                                record_links=False)  # the verification loop's configuration for FIG2/STABLE runs
        wall = time.perf_counter() - t0
        laws.FlightController.step = step
        lat_ms = 1e3 * np.array(lat)
        qp_ms = 1e3 * trace["qp_solve_time_s"]
        results[kind] = dict(rtf=args.duration / wall, step_p50_ms=float(np.percentile(lat_ms, 50)),
                             step_p99_ms=float(np.percentile(lat_ms, 99)), qp_p50_ms=float(np.percentile(qp_ms, 50)),
                             qp_p99_ms=float(np.percentile(qp_ms, 99)))
        r = results[kind]
        print(f"{kind:<15} closed loop {r['rtf']:5.2f}x real time | controller step p50 {r['step_p50_ms']:.3f} ms, "
              f"p99 {r['step_p99_ms']:.3f} ms | OSQP p50 {r['qp_p50_ms']:.3f} ms, p99 {r['qp_p99_ms']:.3f} ms")
    if args.json:
        write_json_atomic(args.json, {"machine": info, "duration_s": args.duration, "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
