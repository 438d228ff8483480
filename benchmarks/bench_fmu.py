"""FMU in the loop vs the direct controller call: real-time factors measured in the same run.

Task 1 from (0, 0, 5) m, DART at 1 kHz, controller at 100 Hz, Gauss-Seidel, both controller
kinds. Per kind, interleaved ``--repeats`` times (the best of each is kept, as the machine may be
shared): the in-process loop (verification.closed_loop.run_closed_loop), the controller FMU with
the in-process plant and the controller + plant FMUs (verification.cosim.run_cosim). The FMU
overhead is quoted in total (run time, FMU set-up included) and per control step in steady state
(FMU set-up, measured separately, taken out). The FMUs are built from the working tree into a
temporary directory first.

Run: ``.venv/bin/python benchmarks/bench_fmu.py [--duration S] [--repeats N] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info, machine_line, write_json_atomic  # noqa: E402

from controller.params import ControllerParams  # noqa: E402
from controller.references import make_reference  # noqa: E402
from fmus.build import build_all  # noqa: E402
from verification.closed_loop import loop_setup, run_closed_loop  # noqa: E402
from verification.cosim import ControllerFmu, run_cosim  # noqa: E402
from verification.robot_model import urdf_path  # noqa: E402


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=5.0, help="simulated time per run [s] (default 5)")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved repetitions, best kept (default 3)")
    ap.add_argument("--json")
    args = ap.parse_args()
    info = machine_info()
    print(machine_line(info))
    urdf = urdf_path()
    ref = make_reference("task1", np.array([0.0, 0.0, 5.0]))
    results = {}
    with tempfile.TemporaryDirectory(prefix="jetcub_bench_fmu_") as tmp:
        t_build = _timed(lambda: build_all(urdf, tmp))
        controller, plant = Path(tmp) / "JetcubController.fmu", Path(tmp) / "JetcubPlant.fmu"
        print(f"built both FMUs in {t_build:.1f} s")
        for kind in ("task-based", "momentum-based"):
            params = ControllerParams(kind=kind)
            setup = loop_setup(urdf, ref, params, args.duration, record_links=False)
            walls = {"direct": [], "controller_fmu": [], "both_fmus": [], "fmu_setup": []}
            for _ in range(args.repeats):
                walls["direct"].append(_timed(lambda: run_closed_loop(urdf, ref, params, args.duration,
                                                                      record_links=False)))
                walls["controller_fmu"].append(_timed(lambda: run_cosim(urdf, ref, params, args.duration,
                                                                        record_links=False, controller_fmu=controller)))
                walls["both_fmus"].append(_timed(lambda: run_cosim(urdf, ref, params, args.duration,
                                                                   controller_fmu=controller, plant_fmu=plant)))
                walls["fmu_setup"].append(_timed(lambda: ControllerFmu(controller, setup.model, setup.params,
                                                                       ref).close()))
            best = {k: min(v) for k, v in walls.items()}
            steps = int(round(args.duration / params.period)) + 1
            r = dict(
                rtf_direct=args.duration / best["direct"], rtf_controller_fmu=args.duration / best["controller_fmu"],
                rtf_both_fmus=args.duration / best["both_fmus"],
                overhead_total_pct=100.0 * (best["controller_fmu"] / best["direct"] - 1.0),
                overhead_steady_pct=100.0 * ((best["controller_fmu"] - best["fmu_setup"]) / best["direct"] - 1.0),
                overhead_per_step_us=1e6 * (best["controller_fmu"] - best["fmu_setup"] - best["direct"]) / steps,
                fmu_setup_ms=1e3 * best["fmu_setup"], wall_s=best, repeats=args.repeats,
            )
            results[kind] = r
            print(f"{kind:<15} real-time factor: direct {r['rtf_direct']:5.2f}x | controller FMU "
                  f"{r['rtf_controller_fmu']:5.2f}x | both FMUs {r['rtf_both_fmus']:5.2f}x | controller-FMU overhead "
                  f"{r['overhead_total_pct']:+.1f} % total, {r['overhead_steady_pct']:+.1f} % steady "
                  f"({r['overhead_per_step_us']:.0f} us/step; FMU set-up {r['fmu_setup_ms']:.0f} ms)")
    if args.json:
        write_json_atomic(args.json, {"machine": info, "duration_s": args.duration, "build_s": t_build,
                                      "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
