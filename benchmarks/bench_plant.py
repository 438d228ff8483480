"""Plant-only speed of the DART simulation (no controller), 1 ms physics steps, and its ratio to
bare DART stepping the same robot.

What is measured, for each joint mode ("ideal" = DART VELOCITY actuators, "torque" = eq. (9)):

* ``advance(u1, u2, 10)`` x 200 calls = 2000 physics steps = 2 s simulated, the call pattern of a
  100 Hz controller. Reported: real-time factor (simulated s / wall s) and microseconds per
  physics step.
* ``advance(u1, u2, 1)`` x 1000 calls (1 s simulated), each call timed on its own: the latency
  of one physics step including the per-call Python overhead (input checks etc.).

Plant vs bare DART (the goal: plant throughput >= 0.8x bare): in the same process, repeats
interleaved (bare, plant, plant with moving thrusts, bare, ...), ratio = bare wall time / plant
wall time of the same 2000 steps within one repeat; min / median / max over repeats.

* bare: a second JetPlant's own world (same URDF, dt, VELOCITY actuators and joint settings),
  started from the same trimmed state; the VELOCITY commands u2 are set once, then per step the
  4 ``addExtForce`` of the constant trim thrusts and ``world.step()`` — nothing else.
* plant: ``advance(0, ±u2, 10)`` x 200 (the batched pattern above, ideal mode).
* plant, moving thrusts: the same with u1 = ±5 N/s per jet (sign flipped with u2), so every
  step has new jet forces, as in the closed loop (informative; not the goal's pattern).
* bare + setCommands every step (informative): world.step() resets the commands, so the bare
  loop's joints stop after its first step while the plant's keep moving; DART's step costs
  ~2.5 us more with moving joints. This row shows the bare loop with its joints kept moving.

Inputs: u1 = 0 (thrusts held at the hover trim), u2 = 0.05 sin(arange(n)) rad/s with its sign
flipped every 0.5 s simulated, so the joints move but stay away from their limits. Every repeat
starts from the same trimmed state (home posture, I_p_B = (0, 0, 5) m); the setup is not timed.
One untimed warm-up run precedes the repeats, which alternate between the two modes (so a
slow phase of a noisy machine hits both); the garbage collector is off while timing.
Timer: time.perf_counter. Statistics over repeats: median and min (min = least disturbed run).

Where the time goes (``--profile``: cProfile of one batched ideal run, 2000 steps, top entries by
own time, on a quiet 2-core machine; cProfile inflates the small calls):

  before (per-step Python: jets, joint-limit clip, divergence check, thrust clip), 125 ms:
    dartpy World.step 2000 calls 44 ms; addExtForce 8000 calls 14 ms; advance 12 ms own;
    _apply_jets 10 ms; _joint_limited 9 ms; numpy reductions (any/all/max) 4855 calls 5 ms;
    np.clip 4202 calls 12 ms cumulative; setCommands 2000 calls 3 ms.
    Without the profiler: bare DART 23.2 us/step, JetPlant 48.6 us/step (ratio 0.48).
  after (per-call planning; world.step(False) keeps forces/commands), 57 ms:
    dartpy World.step 2000 calls 41 ms; _run_ideal 3 ms own; getVelocities 2000 calls 1 ms;
    addExtForce 800 calls 1 ms; ndarray.dot 2403 calls 1 ms; _plan_thrusts 200 calls 1 ms.
    Without the profiler: bare 23.2 us/step, JetPlant 24.0-25 us/step (ratio 0.96-0.97); with
    moving thrusts 29.5-30 us/step (ratio 0.78-0.80: new jet forces every step, 4 clear +
    addExtForce, and DART's step is ~2.5 us slower while the joints move; the bare loop's joints
    stop after its first step). Torque mode: 170 -> 155 us/step.

Run from the repository root::

    .venv/bin/python benchmarks/bench_plant.py [--repeats 5] [--json out/bench_plant.json] [--profile]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import gc
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from plant.dart_plant import JetPlant, PlantConfig  # noqa: E402
from verification.robot.urdf import urdf_path  # noqa: E402

MODES = ("ideal", "torque")
START = np.array([0.0, 0.0, 5.0])  # I_p_B of the trimmed start state [m]
CALLS_10 = 200  # advance(..., 10) calls per run -> 2000 steps
STEPS_PER_CALL = 10
CALLS_1 = 1000  # advance(..., 1) calls per run -> 1000 steps
FLIP_S = 0.5  # sign flip period of u2 [s simulated]
U1_MOVING = 5.0  # |u1| [N/s] of the moving-thrust pattern (±, sign flipped with u2)
GOAL_RATIO = 0.8  # plant throughput / bare DART throughput


from _common import _git_commit, machine_info, machine_line, write_json_atomic  # noqa: E402


# --- the measurements -------------------------------------------------------------------------
def _check_finite(plant: JetPlant, what: str) -> None:
    st = plant.state()
    if not all(np.all(np.isfinite(x)) for x in (st.I_p_B, st.I_R_B, st.s, st.nu, st.T)):
        raise RuntimeError(f"{what}: the plant state is not finite; the timing would be meaningless")


def run_batched(plant: JetPlant, u1: np.ndarray, u2p: np.ndarray, u2n: np.ndarray,
                u1n: np.ndarray | None = None) -> float:
    """Wall time [s] of 200 x advance(..., 10) from the trim state (u1n: u1 of the flipped half periods)."""
    plant.trim(I_p_B=START)
    flip = round(FLIP_S / (plant.config.dt * STEPS_PER_CALL))  # calls per half period
    u1n = u1 if u1n is None else u1n
    inputs = [(u1, u2p) if (i // flip) % 2 == 0 else (u1n, u2n) for i in range(CALLS_10)]
    advance = plant.advance
    gc.disable()
    try:
        t0 = time.perf_counter()
        for u1_, u2 in inputs:
            advance(u1_, u2, STEPS_PER_CALL)
        wall = time.perf_counter() - t0
    finally:
        gc.enable()
    _check_finite(plant, "advance(..., 10)")
    return wall


def run_single(plant: JetPlant, u1: np.ndarray, u2p: np.ndarray, u2n: np.ndarray) -> np.ndarray:
    """Per-call wall times [s] of 1000 x advance(..., 1) from the trim state."""
    plant.trim(I_p_B=START)
    flip = round(FLIP_S / plant.config.dt)
    inputs = [u2p if (i // flip) % 2 == 0 else u2n for i in range(CALLS_1)]
    times = np.empty(CALLS_1)
    advance, clock = plant.advance, time.perf_counter
    gc.disable()
    try:
        for i, u2 in enumerate(inputs):
            t0 = clock()
            advance(u1, u2, 1)
            times[i] = clock() - t0
    finally:
        gc.enable()
    _check_finite(plant, "advance(..., 1)")
    return times


def setup_bare(urdf: Path, u2: np.ndarray):
    """A JetPlant used as a bare DART world: trimmed start, VELOCITY commands u2 set once, and the
    (addExtForce, constant trim force a_k T_k) pairs of its jets."""
    plant = JetPlant(urdf, PlantConfig(joint_mode="ideal"))

    def start():
        plant.trim(I_p_B=START)
        cmd = np.zeros(plant.skel.getNumDofs())
        cmd[plant.dof] = u2
        plant.skel.setCommands(cmd)
        return [(plant.skel.getBodyNode(jet.link).addExtForce, jet.axis * T) for jet, T in zip(plant.jets, plant.T)]

    return plant, start


def run_bare(plant: JetPlant, start, recommand: bool = False) -> float:
    """Wall time [s] of CALLS_10 * STEPS_PER_CALL bare DART steps: 4 addExtForce + world.step().
    ``recommand``: also setCommands(u2) before every step (world.step() resets the commands, so
    the bare loop's joints otherwise stop after its first step)."""
    pairs = start()
    step, zero = plant.world.step, np.zeros(3)
    set_commands, cmd = plant.skel.setCommands, plant.skel.getCommands()
    gc.disable()
    try:
        t0 = time.perf_counter()
        for _ in range(CALLS_10 * STEPS_PER_CALL):
            for add, F in pairs:
                add(F, zero, True, True)
            if recommand:
                set_commands(cmd)
            step()
        wall = time.perf_counter() - t0
    finally:
        gc.enable()
    _check_finite(plant, "bare DART")
    return wall


def bench_vs_bare(urdf: Path, repeats: int) -> dict:
    """Bare DART vs the plant (ideal mode, batched; u1 = 0 and moving thrusts), interleaved."""
    plant = JetPlant(urdf, PlantConfig(joint_mode="ideal"))
    u2p = 0.05 * np.sin(np.arange(plant.n))
    moving = U1_MOVING * np.array([1.0 if k % 2 == 0 else -1.0 for k in range(plant.m)])
    bare, start = setup_bare(urdf, u2p)
    runs = {"bare": lambda: run_bare(bare, start),
            "bare_moving_joints": lambda: run_bare(bare, start, recommand=True),
            "plant": lambda: run_batched(plant, np.zeros(plant.m), u2p, -u2p),
            "plant_moving_thrust": lambda: run_batched(plant, moving, u2p, -u2p, u1n=-moving)}
    for run in runs.values():  # warm-up (untimed)
        run()
    walls = {name: [] for name in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            walls[name].append(run())
    steps = CALLS_10 * STEPS_PER_CALL
    out = {"steps": steps, "u1_moving_N_per_s": U1_MOVING, "goal_ratio": GOAL_RATIO}
    for name, w in walls.items():
        out[name] = {"wall_s": w, "us_per_step_median": statistics.median(w) / steps * 1e6,
                     "us_per_step_min": min(w) / steps * 1e6}
    for name in ("plant", "plant_moving_thrust"):
        ratio = [b / p for b, p in zip(walls["bare"], walls[name])]  # throughput ratio, same repeat
        out[name]["ratio_to_bare"] = ratio
        out[name]["ratio_min"], out[name]["ratio_median"], out[name]["ratio_max"] = \
            min(ratio), statistics.median(ratio), max(ratio)
    return out


def profile_batched(urdf: Path, top: int = 12) -> str:
    """cProfile summary (own time) of one batched ideal-mode run (the setup is not profiled)."""
    import cProfile
    import io
    import pstats

    plant = JetPlant(urdf, PlantConfig(joint_mode="ideal"))
    u2p = 0.05 * np.sin(np.arange(plant.n))
    run_batched(plant, np.zeros(plant.m), u2p, -u2p)  # warm-up
    plant.trim(I_p_B=START)
    flip = round(FLIP_S / (plant.config.dt * STEPS_PER_CALL))
    inputs = [u2p if (i // flip) % 2 == 0 else -u2p for i in range(CALLS_10)]
    u1 = np.zeros(plant.m)
    prof = cProfile.Profile()
    prof.enable()
    for u2 in inputs:
        plant.advance(u1, u2, STEPS_PER_CALL)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(top)
    return "\n".join(line for line in buf.getvalue().splitlines() if line.strip())


def bench_modes(urdf: Path, repeats: int) -> tuple[dict, int]:
    """Both modes, repeats interleaved round-robin so a slow phase of the machine hits both."""
    plants = {mode: JetPlant(urdf, PlantConfig(joint_mode=mode)) for mode in MODES}
    inputs = {}
    for mode, plant in plants.items():
        u2p = 0.05 * np.sin(np.arange(plant.n))
        inputs[mode] = (np.zeros(plant.m), u2p, -u2p)
        # warm-up (untimed): one full run of each pattern
        run_batched(plant, *inputs[mode])
        run_single(plant, *inputs[mode])
    walls = {mode: [] for mode in MODES}
    singles = {mode: [] for mode in MODES}
    for _ in range(repeats):
        for mode in MODES:
            walls[mode].append(run_batched(plants[mode], *inputs[mode]))
    for _ in range(repeats):
        for mode in MODES:
            singles[mode].append(run_single(plants[mode], *inputs[mode]))
    results = {mode: summarize(mode, plants[mode].config.dt, walls[mode], singles[mode]) for mode in MODES}
    return results, plants[MODES[0]].skel.getNumBodyNodes()


def summarize(mode: str, dt: float, walls: list[float], singles: list[np.ndarray]) -> dict:
    sim_s = CALLS_10 * STEPS_PER_CALL * dt
    steps = CALLS_10 * STEPS_PER_CALL
    per_call_means = [float(t.mean()) for t in singles]
    all_single = np.concatenate(singles)
    return {
        "joint_mode": mode,
        "batched": {
            "calls": CALLS_10, "steps_per_call": STEPS_PER_CALL, "simulated_s": sim_s,
            "wall_s": walls,
            "rtf_median": sim_s / statistics.median(walls),
            "rtf_best": sim_s / min(walls),
            "us_per_step_median": statistics.median(walls) / steps * 1e6,
            "us_per_step_min": min(walls) / steps * 1e6,
        },
        "single_step": {
            "calls": CALLS_1,
            "mean_us_per_repeat": [m * 1e6 for m in per_call_means],
            "us_per_call_median_of_means": statistics.median(per_call_means) * 1e6,
            "us_per_call_min_of_means": min(per_call_means) * 1e6,
            "us_per_call_median": float(np.median(all_single)) * 1e6,
            "us_per_call_p99": float(np.percentile(all_single, 99)) * 1e6,
            "us_per_call_min": float(all_single.min()) * 1e6,
            "rtf_median": dt / statistics.median(per_call_means),
        },
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats per measurement (default 5)")
    ap.add_argument("--json", metavar="FILE", help="also write the results to FILE (JSON, atomic)")
    ap.add_argument("--profile", action="store_true", help="also print a cProfile summary of one batched ideal run")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats = {args.repeats}; expected an integer >= 1")

    t_start = time.perf_counter()
    urdf = urdf_path()
    results, n_bodies = bench_modes(urdf, args.repeats)
    vs_bare = bench_vs_bare(urdf, args.repeats)
    probe = JetPlant(urdf, PlantConfig())
    dims = {"n_joints": probe.n, "m_jets": probe.m, "dt_s": probe.config.dt,
            "dart_body_nodes": n_bodies, "dart_dofs": probe.skel.getNumDofs()}
    # numpy/dartpy are imported now, so the versions are the ones actually used
    info = machine_info()

    print("bench_plant: DART plant only, dt = 1 ms, "
          f"{args.repeats} repeats after 1 warm-up (median / min over repeats)")
    print(machine_line(info))
    print(f"model: {dims['dart_body_nodes']} DART body nodes, {dims['dart_dofs']} dofs "
          f"({dims['n_joints']} joints + 6 base), {dims['m_jets']} jets; urdf {urdf.name}")
    print()
    print(f"advance(u1, u2, {STEPS_PER_CALL}) x {CALLS_10} = {CALLS_10 * STEPS_PER_CALL} steps = 2 s simulated")
    print(f"  {'mode':<7} {'RTF med':>9} {'RTF best':>9} {'us/step med':>12} {'us/step min':>12}")
    for mode in MODES:
        b = results[mode]["batched"]
        print(f"  {mode:<7} {b['rtf_median']:>9.1f} {b['rtf_best']:>9.1f} "
              f"{b['us_per_step_median']:>12.1f} {b['us_per_step_min']:>12.1f}")
    print()
    print(f"advance(u1, u2, 1) x {CALLS_1}, latency per call (= one physics step)")
    print(f"  {'mode':<7} {'RTF med':>9} {'mean med':>9} {'mean min':>9} {'call med':>9} {'call p99':>9}"
          f" {'call min':>9}   [us]")
    for mode in MODES:
        s = results[mode]["single_step"]
        print(f"  {mode:<7} {s['rtf_median']:>9.1f} {s['us_per_call_median_of_means']:>9.1f} "
              f"{s['us_per_call_min_of_means']:>9.1f} {s['us_per_call_median']:>9.1f} "
              f"{s['us_per_call_p99']:>9.1f} {s['us_per_call_min']:>9.1f}")
    print()
    print("  RTF med = 1 ms / mean med; mean med/min: median/min over repeats of the mean time per call;")
    print(f"  call med/p99/min: over all {args.repeats * CALLS_1} individually timed calls")
    print()
    b = vs_bare["bare"]
    print(f"plant vs bare DART, {vs_bare['steps']} steps each, {args.repeats} interleaved repeats "
          "(ratio = plant throughput / bare throughput in the same repeat)")
    print(f"  {'':<34} {'us/step med':>12} {'us/step min':>12} {'ratio min':>10} {'ratio med':>10} {'ratio max':>10}")
    print(f"  {'bare (4 addExtForce + step)':<34} {b['us_per_step_median']:>12.1f} {b['us_per_step_min']:>12.1f}")
    bm = vs_bare["bare_moving_joints"]
    print(f"  {'bare + setCommands every step':<34} {bm['us_per_step_median']:>12.1f} {bm['us_per_step_min']:>12.1f}"
          "   (informative: joints keep moving)")
    for name, label in (("plant", "plant, u1 = 0 (the goal's pattern)"),
                        ("plant_moving_thrust", f"plant, u1 = ±{U1_MOVING:g} N/s (thrusts move)")):
        r = vs_bare[name]
        print(f"  {label:<34} {r['us_per_step_median']:>12.1f} {r['us_per_step_min']:>12.1f} "
              f"{r['ratio_min']:>10.2f} {r['ratio_median']:>10.2f} {r['ratio_max']:>10.2f}")
    met = vs_bare["plant"]["ratio_median"] >= GOAL_RATIO
    print(f"  goal: plant >= {GOAL_RATIO:g}x bare (median ratio, u1 = 0 pattern): {'met' if met else 'NOT met'}")
    if args.profile:
        print()
        print("cProfile, one batched ideal run (advance(0, ±u2, 10) x 200), top entries by own time:")
        print(profile_batched(urdf))
    total = time.perf_counter() - t_start
    print(f"total benchmark time: {total:.1f} s")

    if args.json:
        payload = {
            "benchmark": "bench_plant",
            "timestamp_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "git_commit": _git_commit(),
            "machine": info,
            "config": {"repeats": args.repeats, "warmup_runs": 1, "start_I_p_B": START.tolist(),
                       "u1": "zeros", "u2": "0.05*sin(arange(n)) rad/s, sign flipped every 0.5 s",
                       "timer": "time.perf_counter", **dims},
            "results": results,
            "vs_bare": vs_bare,
            "total_wall_s": total,
        }
        write_json_atomic(args.json, payload)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
