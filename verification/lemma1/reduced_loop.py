"""Transitional: the reduced loop now lives in model.py, cases.py and checks.py (this module only
re-exports them until every import has moved)."""

from controller.frames import axis_angle_to_R, quat_rate  # noqa: F401
from verification.lemma1.cases import *  # noqa: F401,F403
from verification.lemma1.cases import GAIN_RANGE  # noqa: F401
from verification.lemma1.checks import *  # noqa: F401,F403
from verification.lemma1.checks import _case_summary, _json_float, _rate_job  # noqa: F401
from verification.lemma1.model import *  # noqa: F401,F403
from verification.lemma1.model import _arr  # noqa: F401
