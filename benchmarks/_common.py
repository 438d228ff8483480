"""Helpers shared by the benchmark scripts: machine info, git commit, atomic JSON."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

def _version(module: str, dist: str) -> str | None:
    mod = sys.modules.get(module)
    v = getattr(mod, "__version__", None) if mod is not None else None
    if v is None:
        try:
            from importlib.metadata import version

            v = version(dist)
        except Exception:
            return None
    return str(v)


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=5)
        if out.returncode != 0:
            return None
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def machine_info() -> dict:
    return {
        "processor": platform.processor() or platform.machine(),
        "machine": platform.machine(),
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": _version("numpy", "numpy"),
        "dartpy": _version("dartpy", "dartpy"),
        "pinocchio": _version("pinocchio", "pin"),
        "platform": platform.platform(),
    }


def machine_line(info: dict) -> str:
    cpu = info["processor"] + (f" ({info['cpu_model']})" if info["cpu_model"] else "")
    return (f"machine: {cpu}, {info['cpu_count']} CPUs, python {info['python']}, numpy {info['numpy']}, "
            f"dartpy {info['dartpy']}, pinocchio {info['pinocchio']}")


def write_json_atomic(path: str, payload: dict) -> None:
    """``payload`` as indented JSON, written atomically (reports.atomic)."""
    from reports.atomic import atomic_write_text

    atomic_write_text(path, json.dumps(payload, indent=2) + "\n")
