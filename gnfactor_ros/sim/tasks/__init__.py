"""The simulated cell's tasks, by name (see base.py for what a task is)."""

from __future__ import annotations

from gnfactor_ros.sim.tasks.articulated import OpenDrawer, PushButton, TurnTap
from gnfactor_ros.sim.tasks.base import Task, VARIANTS
from gnfactor_ros.sim.tasks.blocks import PutBlockInBox, SlideBlock, StackBlocks

TASKS: dict[str, type[Task]] = {cls.name: cls for cls in (
    OpenDrawer, PushButton, SlideBlock, StackBlocks, PutBlockInBox, TurnTap)}


def task_class(name: str) -> type[Task]:
    if name not in TASKS:
        raise ValueError(f'task {name!r}: expected one of {sorted(TASKS)}')
    return TASKS[name]


def variation_count() -> int:
    """Variations over all tasks."""
    return sum(len(cls.variations) for cls in TASKS.values())


__all__ = ['TASKS', 'Task', 'VARIANTS', 'task_class', 'variation_count']
