"""Transitional: the robot description now lives in spec.py (what the robot is) and urdf.py (the
generated URDF); this module only re-exports them until every import has moved."""

from reports.atomic import atomic_write_text  # noqa: F401
from verification.robot.spec import *  # noqa: F401,F403
from verification.robot.urdf import *  # noqa: F401,F403
from verification.robot.urdf import _source_urdf  # noqa: F401
