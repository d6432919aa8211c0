"""Environments that close the perception-action loop (MuJoCo scenes and a fast test env)."""

# `_quiet` first: it imports MJX before the modules that use it
from perceptjax.envs import _quiet  # noqa: F401  # isort: skip
from perceptjax.envs import (
    articulated,
    base,
    door,
    goal_point_mass,
    grasp_pusher,
    intention,
    locomotion,
    manipulation,
    multi_reacher,
    point_mass,
    pusher,
    reacher,
    tactile,
    tasks,
)
from perceptjax.envs.base import ControlEnv, make, register, registered
from perceptjax.envs.tasks import TaskConfig

__all__ = [
    "ControlEnv",
    "TaskConfig",
    "articulated",
    "base",
    "door",
    "goal_point_mass",
    "grasp_pusher",
    "intention",
    "locomotion",
    "make",
    "manipulation",
    "multi_reacher",
    "point_mass",
    "pusher",
    "reacher",
    "register",
    "registered",
    "tactile",
    "tasks",
]
