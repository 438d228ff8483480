"""Helpers shared by test folders: random states, an FMU with an edited modelDescription (a module
of its own: several test folders have a conftest.py, so ``from conftest import ...`` would be
ambiguous)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniform on SO(3) (QR of a Gaussian matrix with the sign fixed)."""
    Q, R = np.linalg.qr(rng.standard_normal((3, 3)))
    Q = Q @ np.diag(np.sign(np.diag(R)))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


def random_state(rng: np.random.Generator, lower: np.ndarray, upper: np.ndarray, speed: float = 1.0) -> dict:
    """A random state in the paper's convention with joints strictly within their limits."""
    n = lower.size
    return dict(
        I_p_B=rng.uniform(-2, 2, 3), I_R_B=random_rotation(rng),
        s=rng.uniform(lower + 0.02, upper - 0.02),
        I_v_B=speed * rng.standard_normal(3), I_omega_B=speed * rng.standard_normal(3),
        ds=speed * rng.standard_normal(n),
    )


def fmu_variant(src: Path, dst: Path, edit) -> Path:
    """A copy of the FMU ``src`` whose modelDescription.xml ``edit(root)`` changed."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                root = ET.fromstring(data)
                edit(root)
                data = ET.tostring(root, encoding="utf-8", xml_declaration=True)
            zout.writestr(item, data)
    return dst
