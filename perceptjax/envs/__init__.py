"""Environments that close the perception-action loop (MuJoCo scenes and a fast test env)."""

from perceptjax.envs import articulated, base, door, point_mass, pusher, reacher
from perceptjax.envs.base import make, register, registered

__all__ = [
    "articulated",
    "base",
    "door",
    "make",
    "point_mass",
    "pusher",
    "reacher",
    "register",
    "registered",
]
