"""Environments that close the perception-action loop (MuJoCo scenes)."""

from perceptjax.envs import articulated

__all__ = ["articulated"]
