"""Estimators: extended Kalman filters (generic, masked, iterated, error-state)."""

from perceptjax.estimation.ekf import (
    Filter,
    FilterHistory,
    ImuGpsFilterConfig,
    ekf_predict,
    ekf_update,
    extended_kalman_filter,
    imu_gps_error_state_ekf,
    kalman_filter,
    run_filter,
)

__all__ = [
    "Filter",
    "FilterHistory",
    "ImuGpsFilterConfig",
    "ekf_predict",
    "ekf_update",
    "extended_kalman_filter",
    "imu_gps_error_state_ekf",
    "kalman_filter",
    "run_filter",
]
