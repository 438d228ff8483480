"""The pinned floating-point environment (controller.numerics), in fresh interpreters: importing
jetcub before numpy pins OpenBLAS's kernels and numpy's dispatch; importing numpy first keeps the
CPU's own choice and sets nothing (so a process and the ones it starts never mix roundings); and
the pin matters: another OpenBLAS kernel gives other last bits of the same product."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import pytest

from controller import numerics

pytestmark = pytest.mark.skipif(not numerics.pinned_env(), reason="the pin is for x86-64 only")

PRODUCT = ("import numpy as np; A = np.random.default_rng(0).standard_normal((60, 60)); "
           "print((A @ A @ A).tobytes().hex()[:64])")


def _run(code: str, **env_over: str | None) -> str:
    env = {k: v for k, v in os.environ.items() if k not in numerics.X86_64_ENV}
    env.update({k: v for k, v in env_over.items() if v is not None})
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_importing_jetcub_first_pins_the_kernels_and_the_dispatch():
    fp = json.loads(_run("import controller, json; from controller import numerics; "
                         "import numpy; print(json.dumps(numerics.fingerprint()))"))
    assert fp["OPENBLAS_CORETYPE"] == "Haswell"
    assert all(lib.endswith(":Haswell") for lib in fp["openblas"]), fp
    assert "X86_V4" not in fp["numpy_dispatch"], fp


def test_importing_numpy_first_sets_nothing_and_keeps_the_cpus_choice():
    out = _run("import numpy, os, controller; from controller import numerics; "
               "print(numerics.pin(), os.environ.get('OPENBLAS_CORETYPE'))")
    assert out == "False None"


def test_a_user_choice_is_kept_and_shown():
    fp = json.loads(_run("import controller, json; from controller import numerics; import numpy; "
                         "print(json.dumps(numerics.fingerprint()))", OPENBLAS_CORETYPE="Sandybridge"))
    assert fp["OPENBLAS_CORETYPE"] == "Sandybridge" and all(x.endswith(":Sandybridge") for x in fp["openblas"])


def test_the_kernel_changes_the_last_bits_which_is_why_it_is_pinned():
    pinned = _run("import controller; " + PRODUCT)
    assert pinned == _run("import controller; " + PRODUCT)  # deterministic under the pin
    assert _run(PRODUCT, OPENBLAS_CORETYPE="Haswell", OPENBLAS_L2_SIZE="512") == pinned
    assert _run(PRODUCT, OPENBLAS_CORETYPE="Sandybridge") != pinned, platform.processor()
