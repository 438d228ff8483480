"""The JSON schemas of the MCAP's jetcub channels (:mod:`reports.mcap_writer`; the channels are
listed in its module docstring): one visible place, topic -> schema name, description, fields.
Every field's description gives its unit and frame; a nullable field is null where the quantity
does not apply to the controller (NaN in the Trace)."""

from __future__ import annotations

from typing import Any


def _f(kind: str, n: int | None, desc: str, nullable: bool = False) -> dict:
    base: dict[str, Any] = {"type": [kind, "null"] if nullable else kind}
    if n is None:
        return {**base, "description": desc}
    return {"type": "array", "items": base, "minItems": n, "maxItems": n, "description": desc}


def channel_schemas(m: int, n: int) -> dict[str, dict]:
    """topic -> JSON schema; ``m`` jets, ``n`` joints."""
    t = _f("number", None, "simulation time [s] of this control step")
    num = lambda k, d, nul=True: _f("number", k, d, nul)  # noqa: E731
    S = {
        "/state/base": ("jetcub.StateBase", "Base (root_link) state, inertial frame I", {
            "t": t, "I_p_B": num(3, "base origin position in I [m]", False),
            "I_q_B": num(4, "base orientation ^I R_B as a unit quaternion (x, y, z, w)", False),
            "I_v_B": num(3, "base origin velocity in I [m/s]"),
            "I_omega_B": num(3, "base angular velocity, I coordinates [rad/s]")}),
        "/state/com": ("jetcub.StateCom", "Centre of mass, inertial frame I", {
            "t": t, "I_p_G": num(3, "CoM position in I [m]", False), "I_v_G": num(3, "CoM velocity in I [m/s]"),
            "com_error": num(3, "I_p_G - I_p_G_ref in I [m]")}),
        "/state/momentum": ("jetcub.StateMomentum", "Angular momentum about the CoM, G[B] (body axes)", {
            "t": t, "G_B_h_w": num(3, "^{G[B]}h_omega, angular momentum about the CoM in body axes [kg m^2/s]"),
            "G_B_h_w_dot": num(3, "its time derivative as the controller evaluates it (G[B]) [N m]")}),
        "/state/joints": ("jetcub.StateJoints",
                          "Joint positions and velocities (order: metadata scenario.joint_names)", {
            "t": t, "s": num(n, "joint positions [rad]"), "ds": num(n, "joint velocities [rad/s]")}),
        "/state/thrust": ("jetcub.StateThrust", "Jet thrusts (order: metadata scenario.jet_names)", {
            "t": t, "T": num(m, "thrust magnitudes [N]"),
            "dT": num(m, "thrust rates [N/s] (see metadata jetcub.dT_source)")}),
        "/reference/com": ("jetcub.ReferenceCom", "CoM reference, inertial frame I", {
            "t": t, "I_p_G_ref": num(3, "desired CoM position in I [m]"),
            "I_v_G_ref": num(3, "desired CoM velocity in I [m/s]")}),
        "/reference/attitude": ("jetcub.ReferenceAttitude", "Attitude reference R_d and its body rates", {
            "t": t, "I_q_d": num(4, "desired base orientation ^I R_d as a unit quaternion (x, y, z, w)", False),
            "d_omega_d": num(3, "desired angular velocity omega_d in desired-body axes [rad/s]"),
            "d_omega_d_dot": num(3, "its time derivative [rad/s^2] (null if the Trace has no omega_d_dot)")}),
        "/attitude": ("jetcub.Attitude", "Scenario attitude angles (controller.references convention) [deg]", {
            "t": t, **{a: _f("number", None, f"actual {a} [deg], on the 360-degree branch nearest {a}_ref", True)
                       for a in ("roll", "pitch", "yaw")},
            **{f"{a}_ref": _f("number", None, f"reference {a} [deg] (continuous)", True)
               for a in ("roll", "pitch", "yaw")}}),
        "/inputs": ("jetcub.Inputs", "Controller outputs held over the control period", {
            "t": t, "u1": num(m, "thrust rates u1 [N/s]"), "u2": num(n, "joint velocities u2 [rad/s]")}),
        "/lemma1": ("jetcub.Lemma1", "Lemma 1 (task-based controller; null for the momentum-based one)", {
            "t": t, "V": num(None, "Lyapunov function V (21)"), "V1": num(None, "1/2 (c0+c1) tr(1 - R_d^T R)"),
            "V2": num(None, "1/2 (c0+c1) h~^T I_0^-1 h~"), "V3": num(None, "1/2 |h~dot + skv + h~|^2"),
            "Vdot": num(None, "dV/dt from (22) along the measured state"),
            "Vdot_closed": num(None, "dV/dt closed form (23)"),
            "assumptions_hold": _f("boolean", None, "Lemma 1's assumptions hold at this step (null: not recorded)",
                                   True),
            "bounds_active": _f("boolean", None, "a QP bound (7b) changes the optimum", True),
            "eq15_residual": num(None, "|^{G[B]}h_omega - I_0 ^B omega_B| (15) [kg m^2/s]"),
            "eq20_residual": num(None, "|sigma_bar + A u1 + B_bar u3| (20)"),
            "h_tilde_w": num(3, "h~ (17a), G[B] [kg m^2/s]"), "h_tilde_w_dot": num(3, "h~dot, G[B] [N m]"),
            "skv": num(3, "vee(skew(R_d^T R)) (18b)")}),
        "/feasibility": ("jetcub.Feasibility", "Rank conditions", {
            "t": t, "sigma_A_Bbar": num(6, "singular values of [A B_bar] (20), descending"),
            "sigma_Jw": num(3, "singular values of J_bar_omega^s (16), descending")}),
        "/qp": ("jetcub.Qp", "QP (7) solve", {
            "t": t, "status": _f("integer", None, "0 solved, else failed (safe input applied)", True),
            "iterations": _f("integer", None, "OSQP iterations", True),
            "solve_time_us": num(None, "solve time [microseconds]")}),
    }
    return {topic: {"title": name, "description": desc, "type": "object", "properties": props,
                    "required": list(props)} for topic, (name, desc, props) in S.items()}
