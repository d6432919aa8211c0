"""Analytic models ``f(x, u)``, ``h(x, u)`` used by estimators and planners."""

from perceptjax.systems import articulation, multirobot, quadrotor_imu_gps

__all__ = ["articulation", "multirobot", "quadrotor_imu_gps"]
