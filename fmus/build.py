"""Build jetcub's two FMI 2.0 co-simulation FMUs: ``JetcubController.fmu`` and ``JetcubPlant.fmu``.

    from fmus.build import build_all
    build_all(urdf)            # -> [fmus/build/JetcubController.fmu, fmus/build/JetcubPlant.fmu]

``urdf`` is the generated robot description (``verification.robot.urdf.urdf_path()``; fmus may
not import verification, so the caller passes it). Each FMU is built in a fresh temporary
directory and its file is replaced atomically (temporary name in the output directory, then
rename). What goes into an FMU:

- the slave script (``fmus/controller_fmu.py`` or ``fmus/plant_fmu.py``) under the module name
  ``jetcub_controller_<hash>`` / ``jetcub_plant_<hash>``: pythonfmu caches slave modules in
  ``sys.modules``, so distinct names let both FMUs, and two builds of one, live in one process;
- the project code it needs, as the package ``jetcub_<kind>_lib_<hash>`` in ``resources/``
  (``controller/`` or ``plant/``, plus the FMI layer ``fmus/fmi_*.py`` and, for the controller,
  ``fmus/controller_interface.py``): the slave imports these bundled
  copies, never whatever ``controller`` the host process may have imported;
- ``resources/robot.urdf``, ``resources/jetcub_bundle.json`` (package name, source hash),
  ``resources/requirements.txt`` (the Python packages the FMU needs, minimum = the versions built
  with) and ``resources/jetcub_python.json`` (the building interpreter, see below);
- ``binaries/linux64/<id>.so`` = the status shim (``fmus/fmi2_status_shim.c``, compiled here with
  ``$CC`` or ``cc``, the FMI headers shipped with fmpy and the building interpreter's ``Python.h``)
  in front of pythonfmu's library ``<id>_pythonfmu.so``, so that a rejected call returns fmi2Error
  and a host without Python can load the FMU (see the shim's comment). ``binaries/win64`` keeps
  pythonfmu's own DLL (unshimmed: a rejected fmi2DoStep returns fmi2Discard there, and it needs a
  host that runs Python).

The hash covers every bundled file, the URDF, the shim source and the pythonfmu version, so the
same sources give the same module names and GUIDs (the recorded interpreter paths are not part of
it).

Running an FMU elsewhere: in a host that already runs Python (fmpy, libcosimpy, ... in a Python
process) the FMU uses the host's interpreter and its packages, as any pythonfmu FMU. In a host
without Python (a plain C program that dlopens the binary), the shim loads the interpreter and
environment the FMU was built with (the shim's comment has the details):

- the shared ``libpython3.x`` of the building interpreter (found here from ``/proc/self/maps`` or
  sysconfig's ``LIBDIR``/``INSTSONAME``/``LDLIBRARY``, the base interpreter's for a venv) is
  dlopen'ed with ``RTLD_GLOBAL`` before pythonfmu's library;
- the interpreter is started with the building ``sys.executable`` as its program name, so it finds
  the same prefix, venv and site-packages (``.pth`` files included) as that executable does;
- what was recorded is compiled into the shim and written to ``resources/jetcub_python.json``
  (for reading only: editing it changes nothing).

Overrides (environment variables of the host process, read at the first ``fmi2Instantiate``; ignored
when the host already runs Python):

- ``JETCUB_FMU_PYTHON``: the Python executable (e.g. ``<venv>/bin/python``) or environment directory
  whose packages the FMU uses instead of the recorded one; the same Python major.minor version;
- ``JETCUB_FMU_LIBPYTHON``: the shared library ``libpython3.x.so...`` to load instead of the recorded
  one.

When the library, the environment or one of the FMU's packages (in a Python host too) is missing,
``fmi2Instantiate`` logs (fmi2Error) what is missing and how to fix it, and returns NULL. The requirements are listed in
``resources/requirements.txt``; ``pythonfmu deploy -f X.fmu`` pip-installs them into the current
environment. Building without the Python headers (``Python.h``) or without a shared libpython
gives FMUs that run in Python hosts only (with a warning here, and that error in a C host).
"""

from __future__ import annotations

import hashlib
import html
import json
import os
import platform
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
import warnings
import zipfile
from importlib.metadata import version
from pathlib import Path
from typing import Any, TypedDict

from reports.atomic import atomic_path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEFAULT_OUT = HERE / "build"
SHIM = HERE / "fmi2_status_shim.c"


class FmuSpec(TypedDict):
    """What defines one FMU (see :data:`FMUS`)."""

    script: Path
    model: str
    packages: tuple[str, ...]
    layer: tuple[str, ...]
    requirements: tuple[str, ...]
    imports: tuple[str, ...]
    options: dict[str, bool]


#: per FMU: slave script, model identifier (= class name), bundled project packages, the fmus modules
#: it imports besides LAYER_FILES, pip requirements and the top-level modules they provide (checked
#: by the shim before pythonfmu imports the slave), and pythonfmu build options
FMUS: dict[str, FmuSpec] = {
    "controller": FmuSpec(script=HERE / "controller_fmu.py", model="JetcubController", packages=("controller",),
                          layer=("fmus/controller_interface.py",), requirements=("numpy", "scipy", "pin", "osqp"),
                          imports=("numpy", "scipy", "pinocchio", "osqp"),
                          options=dict(canHandleVariableCommunicationStepSize=False)),
    "plant": FmuSpec(script=HERE / "plant_fmu.py", model="JetcubPlant", packages=("plant",), layer=(),
                     requirements=("numpy", "dartpy"), imports=("numpy", "dartpy"), options={}),
}
#: environment variables the shim reads in a host without Python (see the module docstring)
ENV_PYTHON = "JETCUB_FMU_PYTHON"
ENV_LIBPYTHON = "JETCUB_FMU_LIBPYTHON"
PYTHON_RECORD = "jetcub_python.json"
#: the FMI layer every FMU bundles (the slaves import it from the bundle)
LAYER_FILES = ("fmus/__init__.py", "fmus/fmi_declarations.py", "fmus/fmi_variables.py", "fmus/fmi_layer.py",
               "controller/numerics.py")  # the floating-point pin, read by both slaves before numpy

_BUILD = """
import sys
from pythonfmu.builder import FmuBuilder
script, dest, doc, options, *files = sys.argv[1:]
opts = {k: v == "1" for k, v in (o.split("=") for o in options.split(",") if o)}
FmuBuilder.build_FMU(script, dest=dest, project_files=files, documentation_folder=doc, **opts)
"""


def _bundled_files(kind: str) -> list[str]:
    """Project files (paths relative to the repository root) bundled in the FMU ``kind``."""
    files = list(LAYER_FILES) + list(FMUS[kind]["layer"])
    for pkg in FMUS[kind]["packages"]:
        files += sorted(str(p.relative_to(ROOT)) for p in (ROOT / pkg).glob("*.py"))
    return list(dict.fromkeys(files))  # controller/numerics.py is also in the controller package


def source_hash(kind: str, urdf: Path) -> str:
    """sha256 of everything that defines the FMU ``kind``."""
    h = hashlib.sha256()
    for rel in [str(FMUS[kind]["script"].relative_to(ROOT)), str(SHIM.relative_to(ROOT))] + _bundled_files(kind):
        h.update(rel.encode() + b"\0" + (ROOT / rel).read_bytes() + b"\0")
    h.update(b"urdf\0" + Path(urdf).read_bytes() + b"\0pythonfmu " + version("pythonfmu").encode())
    return h.hexdigest()


def _libpython(version: str) -> tuple[str, str]:
    """(path, soname) of this interpreter's shared libpython: the library this process has mapped,
    else one in sysconfig's LIBDIR (the base interpreter's in a venv) and nearby; ("", soname) if
    only its name is known (the loader's search path may find it), ("", "") without one."""
    cfg = sysconfig.get_config_var
    prefix = f"libpython{version}"
    try:
        for line in Path("/proc/self/maps").read_text().splitlines():
            fields = line.split(maxsplit=5)  # address perms offset dev inode [path]
            name = Path(fields[5]).name if len(fields) == 6 else ""
            if name.startswith(prefix) and ".so" in name and Path(fields[5]).is_file():
                return fields[5], name
    except OSError:
        pass
    names = [n for n in (cfg("INSTSONAME"), cfg("LDLIBRARY")) if n and n.startswith(prefix) and ".so" in n]
    dirs = [d for d in (cfg("LIBDIR"), cfg("LIBDIR") and cfg("MULTIARCH") and Path(cfg("LIBDIR")) / cfg("MULTIARCH"),
                        cfg("LIBPL"), Path(sys.base_prefix) / "lib") if d]
    for d in dirs:
        for n in names:
            if (Path(d) / n).is_file():
                return str(Path(d) / n), names[0]
    return "", (names[0] if cfg("Py_ENABLE_SHARED") and names else "")


def python_environment() -> dict[str, Any]:
    """What an FMU built by this interpreter records about it (see the module docstring)."""
    version = f"{sys.version_info[0]}.{sys.version_info[1]}"
    lib, soname = _libpython(version)
    include = Path(sysconfig.get_paths()["include"])
    return {"python_executable": sys.executable or "", "prefix": sys.prefix, "base_prefix": sys.base_prefix,
            "site_packages": site.getsitepackages(), "version": version, "full_version": platform.python_version(),
            "libpython": lib, "libpython_soname": soname,
            "python_h": str(include / "Python.h") if (include / "Python.h").is_file() else ""}


def _c_string(text: str) -> str:
    """``text`` as a C string literal (anything but plain path characters as octal escapes)."""
    safe = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789/._-+:,= ")
    return '"' + "".join(chr(b) if chr(b) in safe else f"\\{b:03o}" for b in text.encode()) + '"'


def _embedding(env: dict[str, Any]) -> str:
    """'' if an FMU built here can start its own Python in a host without one, else why not."""
    if not env["python_h"]:
        return f"Python.h not found in {sysconfig.get_paths()['include']} (install the Python {env['version']} headers)"
    if not env["libpython"] and not env["libpython_soname"]:
        return f"the building Python {env['full_version']} ({sys.executable}) has no shared libpython"
    return ""


def _shim_header(kind: str, env: dict[str, Any]) -> str:
    """The generated header with what the shim records (fmi2_status_shim.c's JETCUB_* macros)."""
    spec = FMUS[kind]
    values = {"JETCUB_FMU_NAME": f"{spec['model']}.fmu",
              "JETCUB_FMU_IMPORTS": ",".join(spec["imports"] + ("pythonfmu",)),
              "JETCUB_PYTHON_VERSION": env["version"], "JETCUB_PYTHON_EXECUTABLE": env["python_executable"],
              "JETCUB_PYTHON_PREFIX": env["prefix"], "JETCUB_LIBPYTHON": env["libpython"],
              "JETCUB_LIBPYTHON_SONAME": env["libpython_soname"]}
    lines = [f"#define {k} {_c_string(v)}" for k, v in values.items()]
    reason = _embedding(env)
    lines.append(f"#define JETCUB_NO_EMBEDDING_REASON {_c_string(reason)}" if reason
                 else "#define JETCUB_EMBED_PYTHON 1")
    return "/* generated by fmus/build.py */\n" + "\n".join(lines) + "\n"


def _compile_shim(kind: str, inner_name: str, out: Path, env: dict[str, Any]) -> None:
    import fmpy

    include = Path(fmpy.__file__).parent / "c-code"
    header = out.with_name("jetcub_fmu_env.h")
    header.write_text(_shim_header(kind, env))
    python_include = [f"-I{Path(env['python_h']).parent}"] if not _embedding(env) else []
    cc = os.environ.get("CC", "cc")
    cmd = [cc, "-shared", "-fPIC", "-O2", "-Wall", f"-I{include}", *python_include, "-include", str(header),
           f'-DINNER_LIBRARY="{inner_name}"', str(SHIM), "-o", str(out), "-ldl", "-lpthread"]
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


def build_fmu(kind: str, urdf: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None) -> Path:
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
        env = python_environment()
        no_embedding = _embedding(env)
        if no_embedding:
            warnings.warn(f"{spec['model']}.fmu will run in Python hosts only (a host without Python gets an error "
                          f"from fmi2Instantiate): {no_embedding}", stacklevel=2)
        (stage / PYTHON_RECORD).write_text(json.dumps(dict(
            env, imports=list(spec["imports"]) + ["pythonfmu"], embedding=not no_embedding,
            note=f"what the shim binaries/linux64/{spec['model']}.so has compiled in (editing this file changes "
                 f"nothing); a host without Python loads libpython and starts python_executable's environment; "
                 f"override with the environment variables {ENV_PYTHON} (a Python executable or environment "
                 f"directory) and {ENV_LIBPYTHON} (a shared libpython)"), indent=1) + "\n")
        _documentation(kind, Path(tmp) / "documentation")
        options = dict(canGetAndSetFMUstate=True, canSerializeFMUstate=True, **spec["options"])
        files = [str(lib)] + [str(stage / f) for f in ("robot.urdf", "jetcub_bundle.json", "requirements.txt",
                                                       PYTHON_RECORD)]
        built = Path(tmp) / "out"
        res = subprocess.run([sys.executable, "-c", _BUILD, str(script), str(built), str(Path(tmp) / "documentation"),
                              ",".join(f"{k}={int(v)}" for k, v in options.items()), *files],
                             cwd=stage, capture_output=True, text=True)
        fmu = built / f"{spec['model']}.fmu"
        if res.returncode != 0 or not fmu.is_file():
            raise RuntimeError(f"pythonfmu build of {spec['model']} failed:\n{res.stdout}\n{res.stderr}")
        inner = f"{spec['model']}_pythonfmu.so"
        shim = Path(tmp) / f"{spec['model']}.so"
        _compile_shim(kind, inner, shim, env)
        binary = f"binaries/linux64/{spec['model']}.so"
        with atomic_path(out_dir / f"{spec['model']}.fmu") as tmp_out, zipfile.ZipFile(fmu) as src, \
                zipfile.ZipFile(tmp_out, "w", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                data = src.read(item)
                dst.writestr(f"binaries/linux64/{inner}" if item.filename == binary else item, data)
            dst.write(shim, binary)
    return out_dir / f"{spec['model']}.fmu"


def build_all(urdf: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None) -> list[Path]:
    """Both FMUs: [JetcubController.fmu, JetcubPlant.fmu] in ``out_dir`` (default fmus/build)."""
    return [build_fmu(kind, urdf, out_dir) for kind in FMUS]
