"""FMU in the loop vs the direct controller call: throughput ratios measured in the same run.

Task 1 from (0, 0, 5) m, DART at 1 kHz, controller at 100 Hz, Gauss-Seidel, both controller
kinds. Per kind, ``--repeats`` interleaved rounds (default 5), each: the in-process loop
(verification.loops.closed_loop.run_closed_loop), the controller FMU with the in-process plant and the
controller + plant FMUs (verification.loops.cosim.run_cosim), the trace without link poses in all three.
Each round gives the throughput ratios FMU / direct (= wall direct / wall FMU, the same round, so
a slow phase of a shared machine hits both); the output gives their min / median / max over the
rounds, the real-time factors (median), and the controller FMU's ratio and overhead per control
step in steady state (its set-up, instantiation and initialisation, measured separately and taken
out: ~30 ms, i.e. ~60 µs per step of a 5 s run). The FMUs are built from the working
tree into a temporary directory first.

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
from verification.loops.closed_loop import loop_setup, run_closed_loop  # noqa: E402
from verification.loops.cosim import ControllerFmu, run_cosim  # noqa: E402
from verification.robot.urdf import urdf_path  # noqa: E402


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _spread(x) -> dict:
    x = np.asarray(x, dtype=float)
    return {"min": float(x.min()), "median": float(np.median(x)), "max": float(x.max()), "runs": x.tolist()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0, help="simulated time per run [s] (default 5)")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved rounds per controller (default 5)")
    ap.add_argument("--json")
    args = ap.parse_args()
    info = machine_info()
    print(machine_line(info))
    urdf = urdf_path()
    ref = make_reference("task1")
    results = {}
    with tempfile.TemporaryDirectory(prefix="jetcub_bench_fmu_") as tmp:
        t_build = _timed(lambda: build_all(urdf, tmp))
        controller, plant = Path(tmp) / "JetcubController.fmu", Path(tmp) / "JetcubPlant.fmu"
        print(f"built both FMUs in {t_build:.1f} s")
        for kind in ("task-based", "momentum-based"):
            params = ControllerParams(kind=kind)
            setup = loop_setup(urdf, ref, params, args.duration, record_links=False)
            walls = {"direct": [], "controller_fmu": [], "both_fmus": [], "fmu_setup": []}
            for _ in range(max(args.repeats, 1)):
                # each lambda is called by _timed at once, in this iteration: no late binding
                walls["direct"].append(_timed(lambda: run_closed_loop(urdf, ref, params, args.duration,  # noqa: B023
                                                                      record_links=False)))
                walls["controller_fmu"].append(_timed(lambda: run_cosim(urdf, ref, params,  # noqa: B023
                                                                        args.duration, record_links=False,
                                                                        controller_fmu=controller)))
                walls["both_fmus"].append(_timed(lambda: run_cosim(urdf, ref, params, args.duration,  # noqa: B023
                                                                   controller_fmu=controller, plant_fmu=plant)))
                walls["fmu_setup"].append(_timed(lambda: ControllerFmu(controller, setup.model,  # noqa: B023
                                                                       setup.params, ref).close()))  # noqa: B023
            w = {k: np.array(v) for k, v in walls.items()}
            steps = int(round(args.duration / params.period)) + 1
            r = dict(
                ratio_controller_fmu=_spread(w["direct"] / w["controller_fmu"]),
                ratio_controller_fmu_steady=_spread(w["direct"] / (w["controller_fmu"] - w["fmu_setup"])),
                ratio_both_fmus=_spread(w["direct"] / w["both_fmus"]),
                rtf_direct=float(np.median(args.duration / w["direct"])),
                rtf_controller_fmu=float(np.median(args.duration / w["controller_fmu"])),
                rtf_both_fmus=float(np.median(args.duration / w["both_fmus"])),
                overhead_per_step_us=_spread(1e6 * (w["controller_fmu"] - w["fmu_setup"] - w["direct"]) / steps),
                fmu_setup_ms=float(1e3 * np.median(w["fmu_setup"])), wall_s={k: v.tolist() for k, v in w.items()},
                repeats=len(w["direct"]),
            )
            results[kind] = r
            c, b, o = r["ratio_controller_fmu"], r["ratio_both_fmus"], r["overhead_per_step_us"]
            cs = r["ratio_controller_fmu_steady"]
            print(f"{kind:<15} real-time factor (median of {r['repeats']}): direct {r['rtf_direct']:5.2f}x | "
                  f"controller FMU {r['rtf_controller_fmu']:5.2f}x | both FMUs {r['rtf_both_fmus']:5.2f}x")
            print(f"{'':<15} throughput / direct: controller FMU min {c['min']:.3f} median {c['median']:.3f} max "
                  f"{c['max']:.3f} | both FMUs min {b['min']:.3f} median {b['median']:.3f} max {b['max']:.3f}")
            print(f"{'':<15} without the controller FMU's set-up ({r['fmu_setup_ms']:.0f} ms): controller FMU min "
                  f"{cs['min']:.3f} median {cs['median']:.3f} max {cs['max']:.3f} | overhead {o['median']:.0f} us/step")
    if args.json:
        write_json_atomic(args.json, {"machine": info, "duration_s": args.duration, "build_s": t_build,
                                      "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
