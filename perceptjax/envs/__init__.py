"""Environments that close the perception-action loop (MuJoCo scenes and a fast test env)."""

from perceptjax.envs import articulated, base, door, point_mass, pusher, reacher, tasks
from perceptjax.envs.base import ControlEnv, make, register, registered
from perceptjax.envs.tasks import TaskConfig

__all__ = [
    "ControlEnv",
    "TaskConfig",
    "articulated",
    "base",
    "door",
    "make",
    "point_mass",
    "pusher",
    "reacher",
    "register",
    "registered",
    "tasks",
]
