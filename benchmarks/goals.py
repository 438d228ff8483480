"""The speed goals, each against what the benchmarks of this run measured (their --json files), and
the wall time of the last verification runs found (verdicts.json provenance): one table, every
figure a ratio or a time measured on this machine in this run.

Run by ``make bench`` after the four benchmarks; alone:
``.venv/bin/python benchmarks/goals.py [--bench DIR] [--verify DIR] [--quick DIR]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

#: (goal, threshold, direction): "max" = measured must be <= threshold, "min" = >= threshold
GOALS = {
    "controller step p50, task-based [ms]": (0.25, "max"),
    "controller step p99, task-based [ms]": (0.6, "max"),
    "controller step p50, momentum-based [ms]": (0.15, "max"),
    "plant / bare DART throughput (median ratio)": (0.8, "min"),
    "closed loop, task-based [x real time]": (10.0, "min"),
    "closed loop, momentum-based [x real time]": (12.0, "min"),
    "controller FMU / in-process, task-based (median ratio)": (0.9, "min"),
    "controller FMU / in-process, momentum-based (median ratio)": (0.9, "min"),
    "both FMUs / in-process, task-based (median ratio)": (0.8, "min"),
    "both FMUs / in-process, momentum-based (median ratio)": (0.8, "min"),
    "full jetcub verify [s]": (240.0, "max"),
    "jetcub verify --quick [s]": (30.0, "max"),
}


def _load(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def measured(bench: Path, verify: Path, quick: Path) -> dict[str, tuple[float | None, str]]:
    """{goal: (value or None, how it was measured)}."""
    out: dict[str, tuple[float | None, str]] = {g: (None, "not measured in this run") for g in GOALS}
    cl = _load(bench / "closed_loop.json")
    if cl:
        r = cl["results"]
        src = f"bench_closed_loop, {r['task-based']['repeats']} interleaved runs of {cl['duration_s']:g} s of Task 1"
        out["controller step p50, task-based [ms]"] = (r["task-based"]["step_p50_ms"], src)
        out["controller step p99, task-based [ms]"] = (r["task-based"]["step_p99_ms"], src)
        out["controller step p50, momentum-based [ms]"] = (r["momentum-based"]["step_p50_ms"], src)
        out["closed loop, task-based [x real time]"] = (r["task-based"]["rtf"], src + " (median)")
        out["closed loop, momentum-based [x real time]"] = (r["momentum-based"]["rtf"], src + " (median)")
    pl = _load(bench / "plant.json")
    if pl:
        v = pl["vs_bare"]["plant"]
        out["plant / bare DART throughput (median ratio)"] = (
            v["ratio_median"],
            f"bench_plant, bare DART in the same run (min {v['ratio_min']:.2f}, max {v['ratio_max']:.2f})")
    fm = _load(bench / "fmu.json")
    if fm:
        for kind in ("task-based", "momentum-based"):
            r = fm["results"][kind]
            for key, label in (("ratio_controller_fmu", "controller FMU"), ("ratio_both_fmus", "both FMUs")):
                s = r[key]
                out[f"{label} / in-process, {kind} (median ratio)"] = (
                    s["median"],
                    f"bench_fmu, {r['repeats']} interleaved rounds (min {s['min']:.2f}, max {s['max']:.2f})")
    for goal, folder in (("full jetcub verify [s]", verify), ("jetcub verify --quick [s]", quick)):
        doc = _load(folder / "verdicts.json")
        if doc and doc.get("provenance", {}).get("duration_s") is not None:
            p = doc["provenance"]
            if bool(p.get("quick")) == (goal != "full jetcub verify [s]"):
                out[goal] = (float(p["duration_s"]), f"{folder}/verdicts.json, commit {str(p.get('git_commit'))[:12]}, "
                             f"{p.get('workers')} workers")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bench", default="out/bench", help="folder of the benchmarks' JSON files (default out/bench)")
    ap.add_argument("--verify", default="out/verify", help="output folder of a full jetcub verify (default out/verify)")
    ap.add_argument("--quick", default="out/verify-quick", help="output folder of a jetcub verify --quick")
    args = ap.parse_args(argv)
    rows = measured(Path(args.bench), Path(args.verify), Path(args.quick))
    width = max(len(g) for g in GOALS)
    print(f"speed goals ({sum(1 for v, _ in rows.values() if v is not None)} of {len(GOALS)} measured):")
    print(f"  {'goal':<{width}} {'target':>8} {'measured':>9}  verdict  source")
    for goal, (threshold, direction) in GOALS.items():
        value, src = rows[goal]
        target = f"{'<=' if direction == 'max' else '>='}{threshold:g}"
        if value is None:
            verdict, shown = "-", "-"
        else:
            ok = value <= threshold if direction == "max" else value >= threshold
            verdict, shown = ("met" if ok else "NOT met"), f"{value:.3g}"
        print(f"  {goal:<{width}} {target:>8} {shown:>9}  {verdict:<7}  {src}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
