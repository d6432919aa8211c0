"""Analytic models ``f(x, u)``, ``h(x, u)`` used by estimators and planners."""

from perceptjax.systems import quadrotor_imu_gps

__all__ = ["quadrotor_imu_gps"]
