"""Values printed in the paper that the report draws as reference marks (never as verdicts).

Source: "Position and Attitude Control of an Underactuated Flying Humanoid Robot" (../paper/).
Each constant names its section. Verdicts come from verification/; these only label figures.
"""

from __future__ import annotations

#: Sec. IV E: mean singular values [σ1, σ2, σ3] of J̄_ω^s over Tasks 1–3 (dimensionless as printed)
SV_JW_MEAN: tuple[float, float, float] = (1.2, 1.15, 0.45)
#: Sec. IV E: the ranges as printed ("1.3 < σ1 < 1.15, 1.2 < σ2 < 1.1, 0.35 < σ3 < 0.55"), sorted
SV_JW_RANGE: tuple[tuple[float, float], ...] = ((1.15, 1.3), (1.1, 1.2), (0.35, 0.55))

#: Sec. IV B: gains that "always guarantee a stable behaviour" (open intervals)
STABLE_RANGES: dict[str, tuple[float, float]] = {"c0": (30.0, 75.0), "c1": (30.0, 75.0), "c2": (20.0, 60.0)}

#: Sec. IV D: the JetCat turbines by maximum thrust [N]
JETCAT_MODELS: dict[float, str] = {130.0: "JetCat P130-RX", 220.0: "JetCat P220-RXi"}

#: figure numbers of the paper per scenario (Sec. IV), for captions
PAPER_FIGURES: dict[str, str] = {
    "task1": "Fig. 3 (attitude), Fig. 7 (CoM error)",
    "task2": "Fig. 4 (attitude), Fig. 5 (thrusts), Fig. 7 (CoM error)",
    "task3": "Fig. 6 (attitude), Fig. 7 (CoM error)",
    "chirp": "Fig. 2",
}
