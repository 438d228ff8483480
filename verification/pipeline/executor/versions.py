"""The code version a stored result belongs to: jetcub's sources, the packages' versions, the
robot URDF; the canonical form of a job and its store key."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import shlex
import types
from collections.abc import Callable
from importlib import metadata
from importlib.util import find_spec
from pathlib import Path
from typing import Any

from controller import numerics

#: the distributions whose versions must match between the client and every worker
VERSION_PACKAGES = ("jetcub", "numpy", "dartpy", "pin", "osqp", "scipy", "fmpy", "pythonfmu", "dask", "distributed")
#: jetcub's top-level packages when the distribution's metadata does not list them
_PACKAGES_FALLBACK = ("plant", "controller", "fmus", "verification", "reports")
#: source files that make up the code version (everything else, e.g. built FMUs, is ignored)
SOURCE_SUFFIXES = (".py", ".c", ".h", ".js", ".css", ".json", ".toml")
_SKIP_DIRS = ("__pycache__", "build")


def package_names() -> tuple[str, ...]:
    """jetcub's top-level packages (from the installed distribution's metadata)."""
    try:
        text = metadata.distribution("jetcub").read_text("top_level.txt")
    except metadata.PackageNotFoundError:
        text = None
    names = tuple(sorted(n.strip() for n in (text or "").split() if n.strip()))
    return names or _PACKAGES_FALLBACK


def package_dirs() -> dict[str, Path]:
    """Where this interpreter imports each of jetcub's packages from (without importing them)."""
    out = {}
    for name in package_names():
        spec = find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            out[name] = Path(next(iter(spec.submodule_search_locations)))
    return out


def source_digest(dirs: dict[str, Path] | None = None) -> str:
    """SHA-256 over every source file (``SOURCE_SUFFIXES``) of jetcub's packages: relative path and
    bytes, in a fixed order; ``__pycache__``, ``build`` and hidden folders are skipped. Any edit of a
    source file changes it; where the packages are installed does not."""
    dirs = package_dirs() if dirs is None else dirs
    h = hashlib.sha256()
    for name in sorted(dirs):
        root = dirs[name]
        for path in sorted(root.rglob("*")):
            rel = path.relative_to(root)
            if (not path.is_file() or path.suffix not in SOURCE_SUFFIXES
                    or any(p in _SKIP_DIRS or p.startswith(".") for p in rel.parts[:-1])):
                continue
            data = path.read_bytes()
            h.update(f"{name}/{rel.as_posix()}\0{len(data)}\0".encode())
            h.update(data)
    return h.hexdigest()


def environment_versions() -> dict[str, str]:
    """What must be equal on the client and every worker: Python's version, each of
    ``VERSION_PACKAGES`` (``importlib.metadata``; "not installed" when absent) and
    ``"jetcub sources"`` (:func:`source_digest`)."""
    out = {"python": platform.python_version()}
    for p in VERSION_PACKAGES:
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = "not installed"
    out["jetcub sources"] = source_digest()
    out[NUMERICS_KEY] = numerics_summary()
    return out


#: the key of :func:`environment_versions` that compares the floating-point environment; a worker
#: that differs was started with other OpenBLAS kernels or numpy dispatch (controller.numerics)
NUMERICS_KEY = ("floating-point environment (start the worker with the client's "
                + " ".join(f"{k}={shlex.quote(v)}" for k, v in numerics.pinned_env().items())
                + ", before numpy is imported)")


def numerics_summary() -> str:
    """One line of :func:`controller.numerics.fingerprint`: what decides this process's rounding."""
    fp = numerics.fingerprint()
    libs = ", ".join(fp.get("openblas") or ["no OpenBLAS found"])
    dispatch = "+".join(fp.get("numpy_dispatch") or ["baseline"])
    return f"{fp['machine']}; OpenBLAS {libs} (L2 {fp.get('OPENBLAS_L2_SIZE') or 'from the CPU'}); numpy {dispatch}"


_WORKER_ENV: dict | None = None


def _worker_environment() -> dict[str, str]:
    """environment_versions(), computed once per worker process."""
    global _WORKER_ENV
    if _WORKER_ENV is None:
        _WORKER_ENV = environment_versions()
    return _WORKER_ENV


def code_version(env: dict[str, str] | None = None) -> str:
    """A short hash of :func:`environment_versions` (the sources and every version)."""
    env = environment_versions() if env is None else env
    return hashlib.sha256(json.dumps(env, sort_keys=True).encode()).hexdigest()[:20]


def urdf_digest(path: str | os.PathLike | None = None) -> str:
    """SHA-256 of the robot URDF's content (default: the generated default robot)."""
    if path is None:
        from verification.robot.urdf import urdf_path

        path = urdf_path()
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def canonical(obj: Any) -> Any:
    """A JSON-able form of a job that is equal for equal jobs on every machine and Python run:
    dataclasses by type and fields, dicts by sorted items, floats by repr, arrays by content, a
    plain object (default repr) by its type and attributes. Anything else whose repr names a memory
    address raises ValueError (pass ``keys=`` to :meth:`Executor.map`)."""
    import numpy as np

    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, int):
        return {"int": str(obj)}
    if isinstance(obj, float):
        return {"float": repr(obj)}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"dataclass": f"{type(obj).__module__}.{type(obj).__qualname__}",
                "fields": {f.name: canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)}}
    if isinstance(obj, dict):
        items = [(json.dumps(canonical(k), sort_keys=True), canonical(v)) for k, v in obj.items()]
        return {"dict": sorted(items, key=lambda kv: kv[0])}
    if isinstance(obj, (list, tuple)):
        return {type(obj).__name__: [canonical(v) for v in obj]}
    if isinstance(obj, os.PathLike):
        return {"path": os.fspath(obj)}
    if isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        return {"ndarray": [str(a.dtype), list(a.shape), hashlib.sha256(a.tobytes()).hexdigest()]}
    if isinstance(obj, np.generic):
        return {"numpy": [str(obj.dtype), repr(obj.item())]}
    if isinstance(obj, (types.FunctionType, types.BuiltinFunctionType, type)) and "<" not in obj.__qualname__:
        return {"function": function_name(obj)}  # a module-level function or class: by its name
    text = repr(obj)
    state = _attributes(obj) if " object at 0x" in text else None
    if state:  # a plain object (e.g. an interpolated inertia path): its type and its attributes
        return {"object": f"{type(obj).__module__}.{type(obj).__qualname__}", "state": canonical(state)}
    if " at 0x" in text:
        raise ValueError(f"cannot derive a cache key from a {type(obj).__qualname__} (its repr {text[:60]!r} names a "
                         "memory address): make it a dataclass or pass keys=[...] to map()")
    return {"repr": [f"{type(obj).__module__}.{type(obj).__qualname__}", text]}


def _attributes(obj: Any) -> dict:
    """An object's attributes: its ``__dict__`` and its ``__slots__`` (every class's), sorted."""
    out = dict(getattr(obj, "__dict__", None) or {})
    for cls in type(obj).__mro__:
        slots = cls.__dict__.get("__slots__", ())
        for name in (slots,) if isinstance(slots, str) else slots:
            if name not in ("__dict__", "__weakref__") and hasattr(obj, name):
                out.setdefault(name, getattr(obj, name))
    return dict(sorted(out.items()))


def function_name(fn: Callable) -> str:
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}"


def job_key(fn: Callable, job: Any, code: str, urdf: str, key: str | None = None) -> str:
    """The store key of ``fn(job)``: a hash of the function's name, the job (or the caller's
    ``key``), the code version and the URDF digest."""
    payload = {"fn": function_name(fn), "job": canonical(job) if key is None else {"key": str(key)},
               "code": code, "urdf": urdf}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:32]
