"""Build PdHoverController.fmu (FMI 2.0 co-simulation, pythonfmu) from pd_hover_controller.py.

    python examples/pd_hover_controller/build.py --out DIR [--urdf FILE] [--period 0.01]

What goes into the FMU's resources: the slave script under the module name
``pd_hover_controller_<hash>`` (pythonfmu caches slave modules in ``sys.modules``: two FMUs whose
scripts share a module name cannot live in one process, so the name carries a hash of the
script, the URDF and the options), ``robot.urdf`` (the robot it controls: by default jetcub's
generated URDF, found through ``verification.robot.urdf.urdf_path()`` — the only use of jetcub
here; the controller itself imports nothing from jetcub), ``pd_hover_config.json`` (the options
and the hash, which also makes the GUID deterministic) and ``requirements.txt`` (numpy, pin).

``--period`` sets the control period = DefaultExperiment stepSize = the start value of the
``period`` parameter (jetcub's suite accepts only 0.01 s; another value builds an FMU the
suite's interface check rejects).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sys
import tempfile
from importlib.metadata import version
from pathlib import Path

HERE = Path(__file__).resolve().parent
SLAVE = HERE / "pd_hover_controller.py"
MODEL = "PdHoverController"
REQUIREMENTS = ("numpy", "pin")


def default_urdf() -> Path:
    """jetcub's generated robot URDF (generated on first use)."""
    sys.path.insert(0, str(HERE.parents[1]))
    from verification.robot.urdf import urdf_path

    return Path(urdf_path())


def build(out_dir, urdf=None, period: float = 0.01) -> Path:
    """Build ``out_dir/PdHoverController.fmu`` (pythonfmu runs in this process: it imports the slave
    module under its hashed name) and return its path."""
    from pythonfmu.builder import FmuBuilder

    urdf = Path(urdf) if urdf is not None else default_urdf()
    if not urdf.is_file():
        raise ValueError(f"urdf '{urdf}' does not exist; expected the jetcub robot URDF")
    if not period > 0:
        raise ValueError(f"period = {period!r}; expected a positive time [s]")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    options = {"period": float(period)}
    h = hashlib.sha256()
    for part in (SLAVE.read_bytes(), urdf.read_bytes(), json.dumps(options, sort_keys=True).encode(),
                 version("pythonfmu").encode()):
        h.update(part + b"\0")
    sha = h.hexdigest()
    module = f"pd_hover_controller_{sha[:10]}"
    with tempfile.TemporaryDirectory(prefix="pd_hover_fmu_") as tmp:
        stage = Path(tmp)
        script = stage / f"{module}.py"
        shutil.copy2(SLAVE, script)
        shutil.copy2(urdf, stage / "robot.urdf")
        (stage / "pd_hover_config.json").write_text(json.dumps(dict(options, sha256=sha, module=module)) + "\n")
        (stage / "requirements.txt").write_text("".join(f"{r}>={version(r)}\n" for r in REQUIREMENTS))
        fmu = FmuBuilder.build_FMU(script, dest=stage / "out",
                                   project_files=[stage / n for n in ("robot.urdf", "pd_hover_config.json",
                                                                      "requirements.txt")],
                                   canHandleVariableCommunicationStepSize=False)
        target = out_dir / f"{MODEL}.fmu"
        shutil.move(str(fmu), target)
    return target


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Build PdHoverController.fmu, a foreign flight controller for "
                                                 "jetcub's suite")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--urdf", help="robot URDF (default: jetcub's generated one)")
    parser.add_argument("--period", type=float, default=0.01, help="control period = step size [s] (default 0.01)")
    args = parser.parse_args(argv)
    print(build(args.out, args.urdf, args.period))
    return 0


if __name__ == "__main__":
    sys.exit(main())
