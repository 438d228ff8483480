"""The plans of the robustness campaign (verification.pipeline.robustness): what it flies.

:class:`RobustnessPlan` states the axes, controllers, tasks, run length, search grid, the random
combinations and the flame-outs; :data:`FULL` is ``jetcub robustness``, :data:`QUICK` the section
of ``jetcub verify --quick``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

from verification.loops.imperfections import AXES, BY_NAME
from verification.search.margins import MarginSearch

CONTROLLERS = ("task-based", "momentum-based")
TASKS = ("task1", "task2", "task3")
TASK_NAMES = {"task1": "Task 1", "task2": "Task 2", "task3": "Task 3"}
JETS = ("left_arm", "right_arm", "left_foot", "right_foot")
DEFAULT_SEED = 20261213


@dataclass(frozen=True)
class RobustnessPlan:
    """What a robustness campaign flies: ``axes`` (names of verification.loops.imperfections.AXES),
    ``controllers``, ``tasks``, ``duration`` [s] of every run (None: each task's full length),
    ``grid`` (intervals of each search's grid), ``quick`` (the axes' quick brackets),
    ``combos`` / ``combo_axes`` (the random combinations), the flame-outs: ``fault_jets`` at
    ``fault_t`` [s] in ``fault_task``; ``brackets``: {axis: (hi, tol)} replacing an axis's own."""

    axes: tuple[str, ...] = tuple(a.name for a in AXES)
    controllers: tuple[str, ...] = CONTROLLERS
    tasks: tuple[str, ...] = TASKS
    duration: float | None = None
    grid: int = 3
    quick: bool = False
    combos: int = 12
    combo_axes: int = 3
    fault_jets: tuple[str, ...] = JETS
    fault_t: float = 5.0
    fault_task: str = "task1"
    brackets: tuple = ()  # ((axis, (hi, tol)), ...): a dict's items, frozen

    def __post_init__(self) -> None:
        if isinstance(self.brackets, dict):
            object.__setattr__(self, "brackets", tuple(sorted(self.brackets.items())))
        bad = [a for a in self.axes if a not in BY_NAME]
        if bad:
            raise ValueError(f"RobustnessPlan: axes {bad} unknown; expected some of {', '.join(BY_NAME)}")
        bad = [c for c in self.controllers if c not in CONTROLLERS]
        if bad:
            raise ValueError(f"RobustnessPlan: controllers {bad}; expected some of {CONTROLLERS}")
        bad = [t for t in self.tasks + (self.fault_task,) if t not in TASKS]
        if bad:
            raise ValueError(f"RobustnessPlan: tasks {bad}; expected some of {TASKS}")
        if self.combo_axes < 1 or self.combos < 0:
            raise ValueError("RobustnessPlan: combos >= 0 and combo_axes >= 1 expected")

    def bracket(self, axis: str) -> tuple[float, float]:
        """(hi, tol) of ``axis`` in this plan."""
        a = BY_NAME[axis]
        if axis in dict(self.brackets):
            return cast(tuple[float, float], tuple(float(x) for x in dict(self.brackets)[axis]))  # (hi, tol)
        if self.quick:
            return (a.quick_hi if a.quick_hi is not None else a.hi), (a.quick_tol if a.quick_tol is not None else a.tol)
        return a.hi, a.tol

    def search(self, axis: str) -> MarginSearch:
        a = BY_NAME[axis]
        hi, tol = self.bracket(axis)
        return MarginSearch(hi, tol, self.grid, a.values)

    def describe(self) -> str:
        length = "full length" if self.duration is None else f"the first {self.duration:g} s"
        return (f"{len(self.axes)} axes × {len(self.controllers)} controllers × {len(self.tasks)} tasks "
                f"({', '.join(self.tasks)}, {length}); grid of {self.grid} interval(s) then bisection; "
                f"{self.combos} random combinations of {self.combo_axes} axes; flame-out of "
                f"{', '.join(self.fault_jets) or 'no jet'} at t = {self.fault_t:g} s in {self.fault_task}")


#: ``jetcub robustness``: every axis, both controllers, Tasks 1-3 full length
FULL = RobustnessPlan()
#: the section of ``jetcub verify --quick`` (and ``jetcub robustness --quick``): three axes, Task 1's
#: first 5 s, the quick brackets (no grid: the bracket's ends, then the bisection), one flame-out
QUICK = RobustnessPlan(axes=("jet-lag", "meas-delay", "mass"), tasks=("task1",), duration=5.0, grid=1, quick=True,
                       combos=0,
                       fault_jets=("left_arm",), fault_t=2.5)


__all__ = ["CONTROLLERS", "DEFAULT_SEED", "FULL", "JETS", "QUICK", "TASKS", "TASK_NAMES", "RobustnessPlan"]
