"""The values printed in the paper: the one home of every number jetcub takes from it.

Source: "Position and Attitude Control of an Underactuated Flying Humanoid Robot" (the spec).
Each constant names its section; SI units unless the name says otherwise. Choices the paper
leaves open are not here: they live next to the code that makes them and say "ours".

This module has no dependencies (not even numpy), so every layer may import it — the report
too, which otherwise sees no simulation code.
"""

from __future__ import annotations

import math

# --- Sec. IV A: simulation environment -----------------------------------------------------------
#: controller rate 100 Hz
CONTROL_PERIOD = 0.01  # [s]
#: physics step of the simulator, 1 ms
PHYSICS_STEP = 1e-3  # [s]

# --- Sec. IV B: input bounds of the QP (7b) and the performance comparison -----------------------
#: |u1| < 100 N/s
U1_MAX = 100.0  # [N/s]
#: |u2| < 45 deg/s
U2_MAX = math.radians(45.0)  # [rad/s]
#: chirp α = α0 + A_m sin(2π(f0 t + k t²/2)) on roll, pitch and yaw
CHIRP_AMPLITUDE = math.radians(7.5)  # [rad] A_m
CHIRP_F0 = 0.2  # [Hz] f0
CHIRP_K = 0.0175  # [1/s²] k
#: gains that "always guarantee a stable behaviour" (open intervals, Sec. IV B)
STABLE_RANGES: dict[str, tuple[float, float]] = {"c0": (30.0, 75.0), "c1": (30.0, 75.0), "c2": (20.0, 60.0)}
#: "we performed 30 experiments by choosing randomly the values of c0, c1, c2 in between the stable range"
FIG2_EXPERIMENTS = 30

# --- Sec. IV C: Task 1 ---------------------------------------------------------------------------
#: hovering "at 5 m from the ground"
HOVER_HEIGHT = 5.0  # [m]
TASK1_YAW_RATE = 1.0  # [rad/s] spinning speed
TASK1_AMPLITUDE = math.radians(15.0)  # [rad] roll and pitch amplitude
TASK1_FREQUENCY = 0.25  # [Hz]

# --- Sec. IV D: Tasks 2 and 3 --------------------------------------------------------------------
FLIGHT_SPEED = 30.0 / 3.6  # [m/s] 30 km/h
FLIGHT_PITCH = math.radians(-60.0)  # [rad] constant pitch while flying
#: Task 2 "bring its velocity to zero in 5 s"; Task 3 "the turning manoeuvre happens in 5 s"
MANOEUVRE_DURATION = 5.0  # [s]
#: Task 2: "after two seconds, rotate along the yaw angle by 90 deg"
TASK2_YAW_DELAY = 2.0  # [s]
TASK2_YAW_CHANGE = math.radians(90.0)  # [rad]
#: Task 3: "turn by 90 deg and fly along the y CoM direction"
TASK3_TURN = math.radians(90.0)  # [rad]
#: Fig. 7: "during Task 1-3 the CoM error remain small along all directions, with a magnitude
#: smaller than 0.06 m"; Task 2: "a peak of 0.3 and -0.15 m of error along the x and z directions"
COM_ERROR_BOUND = 0.06  # [m]
TASK2_COM_PEAK = 0.3  # [m]
#: JetCat P130-RX (arms) and P220-RXi (feet), maximum thrust
T_MAX_ARM = 130.0  # [N]
T_MAX_FOOT = 220.0  # [N]
JETCAT_MODELS: dict[float, str] = {T_MAX_ARM: "JetCat P130-RX", T_MAX_FOOT: "JetCat P220-RXi"}
#: "the robot weight, including the turbines, is around 40 kg"
ROBOT_MASS = 40.0  # [kg]

# --- Sec. IV E: feasibility of the angular momentum constraint -----------------------------------
#: mean singular values [σ1, σ2, σ3] of J̄_ω^s over Tasks 1-3 (units as printed)
SV_JW_MEAN: tuple[float, float, float] = (1.2, 1.15, 0.45)
#: the ranges as printed ("1.3 < σ1 < 1.15, 1.2 < σ2 < 1.1, 0.35 < σ3 < 0.55"), sorted
SV_JW_RANGE: tuple[tuple[float, float], ...] = ((1.15, 1.3), (1.1, 1.2), (0.35, 0.55))
