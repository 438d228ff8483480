"""The Trace: the one type that checks and reports consume (written by verification's loops).

A Trace is a dict of per-control-step arrays (``rows``) and a JSON-able dict (``meta``).
:meth:`Trace.save` writes one ``.npz`` (rows as arrays, meta as JSON) to a temporary name and
renames it, so a file under its final name is always complete; :meth:`Trace.load` reads it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class Trace:
    """Per control step k (rows; SI units, inertial frame I unless the name says otherwise):

    t [s]; I_p_B, I_v_B, I_omega_B (base); I_R_B, I_R_d (k,3,3); rpy, rpy_ref [rad] (scenario
    attitude, see controller.references); I_p_G, I_v_G (CoM, from DART), I_p_G_ref, I_v_G_ref;
    com_error [m]; rot_error [rad] (geodesic angle R_dᵀR); omega_d [rad/s] (desired body rate);
    s [rad], ds [rad/s] (CONTROLLED order); T [N]; u1 [N/s]; u2 [rad/s]; jet_p [m], jet_l
    (k,m,3: jet points and unit thrust directions); qp_status (0 ok), qp_iterations,
    qp_solve_time_s; residual (= eq20_residual: |σ̄ + A u1 + B̄ u3|); sv_A_B (k,6); sv_Jw (k,3);
    V, V1, V2, V3, Vdot (22), Vdot_closed (23); h_tilde_w, h_tilde_w_dot, skv (k,3, G[B]);
    eq15_residual [kg m²/s]; inertia_drift [kg m²]; Vm; bounds_active (a QP bound has a nonzero
    dual); with record_links: link_p (k,nb,3) [m], link_q (k,nb,4) quaternion (x,y,z,w) of every
    DART body, names and parents in meta['link_names'], meta['link_parents']. An imperfect loop
    (meta['imperfections']: verification.loops.closed_loop.record_imperfect_row) adds T_cmd [N]
    (commanded thrust; T is the actual one), T_lo, T_hi [N] (the actual thrust's bounds in force),
    plant_thrust_rate_limits, plant_thrust_bound_clips (cumulative), u1_applied, u2_applied (after
    the command delay), meas_t [s], meas_I_p_B, meas_I_R_B (the reading the controller used).
    meta: scenario configuration (scenario, controller kind, joint mode, duration, gains, limits,
    joint and jet names, trim)."""

    meta: dict = field(default_factory=dict)
    rows: dict = field(default_factory=dict)

    def append(self, **values: Any) -> None:
        for k, v in values.items():
            self.rows.setdefault(k, []).append(v)

    def finish(self) -> Trace:
        self.rows = {k: np.asarray(v) for k, v in self.rows.items()}
        return self

    def __getitem__(self, key: str) -> np.ndarray:
        return self.rows[key]

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz) atomically: temporary file in the same directory, then rename."""
        from .atomic import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp:
            rows: dict[str, Any] = {k: np.asarray(v) for k, v in self.rows.items()}
            with open(tmp, "wb") as f:
                np.savez_compressed(f, __meta__=np.array(json.dumps(self.meta)), **rows)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z["__meta__"]))
            rows = {k: z[k] for k in z.files if k != "__meta__"}
        return cls(meta=meta, rows=rows)
