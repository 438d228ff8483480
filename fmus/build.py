"""Build jetcub's two FMI 2.0 co-simulation FMUs: ``JetcubController.fmu`` and ``JetcubPlant.fmu``.

    from fmus.build import build_all
    build_all(urdf)            # -> [fmus/build/JetcubController.fmu, fmus/build/JetcubPlant.fmu]

``urdf`` is the generated robot description (``verification.robot_model.urdf_path()``; fmus may
not import verification, so the caller passes it). Each FMU is built in a fresh temporary
directory and its file is replaced atomically (temporary name in the output directory, then
rename). What goes into an FMU:

- the slave script (``fmus/controller_fmu.py`` or ``fmus/plant_fmu.py``) under the module name
  ``jetcub_controller_<hash>`` / ``jetcub_plant_<hash>``: pythonfmu caches slave modules in
  ``sys.modules``, so distinct names let both FMUs, and two builds of one, live in one process;
- the project code it needs, as the package ``jetcub_<kind>_lib_<hash>`` in ``resources/``
  (``controller/`` or ``plant/``, plus ``fmus/fmi_layer.py``): the slave imports these bundled
  copies, never whatever ``controller`` the host process may have imported;
- ``resources/robot.urdf``, ``resources/jetcub_bundle.json`` (package name, source hash) and
  ``resources/requirements.txt`` (the Python packages the FMU needs, minimum = the versions built
  with);
- ``binaries/linux64/<id>.so`` = the status shim (``fmus/fmi2_status_shim.c``, compiled here with
  ``$CC`` or ``cc``) in front of pythonfmu's library ``<id>_pythonfmu.so``, so that a rejected call
  returns fmi2Error (see the shim's comment). ``binaries/win64`` keeps pythonfmu's own DLL
  (unshimmed: a rejected fmi2DoStep returns fmi2Discard there).

The hash covers every bundled file, the URDF, the shim source and the pythonfmu version, so the
same sources give the same module names and GUIDs.

Running an FMU elsewhere: the binary does not link libpython; it runs inside the host's Python
(fmpy, libcosimpy, ... in a Python process, with numpy, pinocchio, osqp, scipy or dartpy
installed). Install the requirements shipped in the FMU with ``pythonfmu deploy -f X.fmu`` (pip
into the current environment). A C host needs ``LD_PRELOAD=<libpython3.x.so>`` and ``PYTHONPATH``
pointing at a site-packages with those packages.
"""

from __future__ import annotations

import hashlib
import html
import json
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from importlib.metadata import version
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEFAULT_OUT = HERE / "build"
SHIM = HERE / "fmi2_status_shim.c"

#: per FMU: slave script, model identifier (= class name), bundled project packages, pip requirements
FMUS = {
    "controller": dict(script=HERE / "controller_fmu.py", model="JetcubController", packages=("controller",),
                       requirements=("numpy", "scipy", "pin", "osqp"),
                       options=dict(canHandleVariableCommunicationStepSize=False)),
    "plant": dict(script=HERE / "plant_fmu.py", model="JetcubPlant", packages=("plant",),
                  requirements=("numpy", "dartpy"), options={}),
}
LAYER_FILES = ("fmus/__init__.py", "fmus/fmi_layer.py")

_BUILD = """
import sys
from pythonfmu.builder import FmuBuilder
script, dest, doc, options, *files = sys.argv[1:]
opts = {k: v == "1" for k, v in (o.split("=") for o in options.split(",") if o)}
FmuBuilder.build_FMU(script, dest=dest, project_files=files, documentation_folder=doc, **opts)
"""


def _bundled_files(kind: str) -> list[str]:
    """Project files (paths relative to the repository root) bundled in the FMU ``kind``."""
    files = list(LAYER_FILES)
    for pkg in FMUS[kind]["packages"]:
        files += sorted(str(p.relative_to(ROOT)) for p in (ROOT / pkg).glob("*.py"))
    return files


def source_hash(kind: str, urdf: Path) -> str:
    """sha256 of everything that defines the FMU ``kind``."""
    h = hashlib.sha256()
    for rel in [str(FMUS[kind]["script"].relative_to(ROOT)), str(SHIM.relative_to(ROOT))] + _bundled_files(kind):
        h.update(rel.encode() + b"\0" + (ROOT / rel).read_bytes() + b"\0")
    h.update(b"urdf\0" + Path(urdf).read_bytes() + b"\0pythonfmu " + version("pythonfmu").encode())
    return h.hexdigest()


def _compile_shim(inner_name: str, out: Path) -> None:
    import fmpy

    include = Path(fmpy.__file__).parent / "c-code"
    cc = os.environ.get("CC", "cc")
    cmd = [cc, "-shared", "-fPIC", "-O2", "-Wall", f"-I{include}", f'-DINNER_LIBRARY="{inner_name}"', str(SHIM),
           "-o", str(out), "-ldl", "-lpthread"]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True)
    except FileNotFoundError:
        raise RuntimeError(f"building the FMU status shim needs a C compiler: '{cc}' not found (set $CC)") from None
    if res.returncode != 0:
        raise RuntimeError(f"compiling {SHIM.name} failed ({' '.join(cmd)}):\n{res.stderr}")


def _documentation(kind: str, folder: Path) -> None:
    spec = FMUS[kind]
    doc = spec["script"].read_text().split('"""')[1]
    folder.mkdir()
    folder.joinpath("index.html").write_text(
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{spec['model']}</title></head><body>"
        f"<h1>{spec['model']}</h1><pre>{html.escape(doc)}</pre>"
        f"<h2>Deploy</h2><pre>pythonfmu deploy -f {spec['model']}.fmu   # pip install -r resources/requirements.txt"
        f"</pre></body></html>\n")


def build_fmu(kind: str, urdf, out_dir=None) -> Path:
    """Build the FMU ``kind`` ('controller' or 'plant') into ``out_dir`` (default fmus/build)."""
    if kind not in FMUS:
        raise ValueError(f"build_fmu: kind = {kind!r}; expected one of {', '.join(FMUS)}")
    urdf = Path(urdf)
    if not urdf.is_file():
        raise ValueError(f"build_fmu: urdf = '{urdf}' does not exist; expected the generated robot URDF")
    spec = FMUS[kind]
    out_dir = Path(out_dir) if out_dir is not None else DEFAULT_OUT
    out_dir.mkdir(parents=True, exist_ok=True)
    sha = source_hash(kind, urdf)
    module, package = f"jetcub_{kind}_{sha[:10]}", f"jetcub_{kind}_lib_{sha[:10]}"
    with tempfile.TemporaryDirectory(prefix=f"jetcub_{kind}_fmu_") as tmp:
        stage = Path(tmp) / "stage"
        lib = stage / package
        for rel in _bundled_files(kind):
            (lib / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, lib / rel)
        (lib / "__init__.py").write_text(f'"""jetcub code bundled in {spec["model"]}.fmu (source sha256 {sha})."""\n')
        script = stage / f"{module}.py"
        shutil.copy2(spec["script"], script)
        shutil.copy2(urdf, stage / "robot.urdf")
        (stage / "jetcub_bundle.json").write_text(json.dumps({"package": package, "sha256": sha, "kind": kind}) + "\n")
        (stage / "requirements.txt").write_text("".join(f"{r}>={version(r)}\n" for r in spec["requirements"]))
        _documentation(kind, Path(tmp) / "documentation")
        options = dict(canGetAndSetFMUstate=True, canSerializeFMUstate=True, **spec["options"])
        files = [str(lib), str(stage / "robot.urdf"), str(stage / "jetcub_bundle.json"), str(stage / "requirements.txt")]
        built = Path(tmp) / "out"
        res = subprocess.run([sys.executable, "-c", _BUILD, str(script), str(built), str(Path(tmp) / "documentation"),
                              ",".join(f"{k}={int(v)}" for k, v in options.items()), *files],
                             cwd=stage, capture_output=True, text=True)
        fmu = built / f"{spec['model']}.fmu"
        if res.returncode != 0 or not fmu.is_file():
            raise RuntimeError(f"pythonfmu build of {spec['model']} failed:\n{res.stdout}\n{res.stderr}")
        inner = f"{spec['model']}_pythonfmu.so"
        shim = Path(tmp) / f"{spec['model']}.so"
        _compile_shim(inner, shim)
        fd, tmp_out = tempfile.mkstemp(prefix=f".{spec['model']}.", suffix=".fmu.tmp", dir=out_dir)
        os.close(fd)
        try:
            binary = f"binaries/linux64/{spec['model']}.so"
            with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp_out, "w", zipfile.ZIP_DEFLATED) as dst:
                for item in src.infolist():
                    data = src.read(item)
                    dst.writestr(f"binaries/linux64/{inner}" if item.filename == binary else item, data)
                dst.write(shim, binary)
            os.chmod(tmp_out, 0o644)  # mkstemp creates 0600
            os.replace(tmp_out, out_dir / f"{spec['model']}.fmu")
        except BaseException:
            Path(tmp_out).unlink(missing_ok=True)
            raise
    return out_dir / f"{spec['model']}.fmu"


def build_all(urdf, out_dir=None) -> list[Path]:
    """Both FMUs: [JetcubController.fmu, JetcubPlant.fmu] in ``out_dir`` (default fmus/build)."""
    return [build_fmu(kind, urdf, out_dir) for kind in FMUS]
