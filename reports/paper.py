"""Values printed in the paper that the report draws as reference marks (never as verdicts).

Source: "Position and Attitude Control of an Underactuated Flying Humanoid Robot" (../paper/).
Each constant names its section. Verdicts come from verification/; these only label figures.
"""

from __future__ import annotations

# the printed values have one home, controller/paper.py (a dependency-free constants module: the
# one part of the simulation packages the report may import)
from controller.paper import JETCAT_MODELS, STABLE_RANGES, SV_JW_MEAN, SV_JW_RANGE  # noqa: F401

#: figure numbers of the paper per scenario (Sec. IV), for captions
PAPER_FIGURES: dict[str, str] = {
    "task1": "Fig. 3 (attitude), Fig. 7 (CoM error)",
    "task2": "Fig. 4 (attitude), Fig. 5 (thrusts), Fig. 7 (CoM error)",
    "task3": "Fig. 6 (attitude), Fig. 7 (CoM error)",
    "chirp": "Fig. 2",
}
