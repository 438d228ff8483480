"""RANK-A-BBAR and SV-JW as properties at random states near home (hypothesis, ``ci`` profile):
σ_6([A B̄])/σ_1 ≥ 1e-3 (Diagnostics.sv_A_B of a real FlightController.step: pinocchio + OSQP) and
σ_3(J̄_ω^s) ≥ 0.1 (Kinematics.Jbar_w_s), paper Sec. III (rank [A B̄] = 6) and Sec. IV E."""

from __future__ import annotations

import numpy as np
from hypothesis import given

from controller.signals import Measurement
from verification.search.explore import RANK_RATIO_MIN, SV_JW_MIN, evaluate_rank
from verification.search.strategies import flight_states


def test_rank_conditions_near_home(model):
    @given(flight_states(model))
    def prop(x):
        m = evaluate_rank(x)
        sv = np.array(m["sv_A_B"])
        assert sv.shape == (6,) and np.all(np.diff(sv) <= 0)
        assert m["ratio"] >= RANK_RATIO_MIN, (m["ratio"], sv)
        assert m["sv3"] >= SV_JW_MIN, m["sv_Jw"]
        # the controller's σ(J̄_ω^s) are those of the model's J̄_ω^s at the measured state
        k = model.evaluate(x["I_p_B"], x["I_R_B"], x["s"])
        np.testing.assert_allclose(m["sv_Jw"], np.linalg.svd(k.Jbar_w_s, compute_uv=False), rtol=1e-12)

    prop()


def test_rank_at_home_trim(model):
    """At the home posture with trim thrusts (least squares of A T = m g e3) both margins hold
    with room: measured σ_6/σ_1 = 0.064, σ(J̄_ω^s) = [1.81, 1.69, 0.51]."""
    k = model.evaluate(np.zeros(3), np.eye(3), model.home)
    T = np.linalg.lstsq(k.A, model.gravity_wrench(), rcond=None)[0]
    x = dict(I_p_B=np.array([0.0, 0.0, 5.0]), I_R_B=np.eye(3), I_v_B=np.zeros(3), I_omega_B=np.zeros(3),
             s=model.home, ds=np.zeros(model.n), T=T)
    Measurement(**x)  # a valid measurement
    m = evaluate_rank(x)
    assert m["ratio"] >= 10 * RANK_RATIO_MIN
    assert m["sv3"] >= 4 * SV_JW_MIN
