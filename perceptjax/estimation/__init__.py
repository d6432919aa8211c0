"""Estimators: extended Kalman filters (generic, masked, iterated, error-state), particle
filters with in-jit resampling, and information measures."""

from perceptjax.estimation.ekf import (
    Filter,
    FilterHistory,
    ImuGpsFilterConfig,
    availability_update,
    ekf_predict,
    ekf_update,
    extended_kalman_filter,
    imu_gps_error_state_ekf,
    kalman_filter,
    run_filter,
    sequential_update,
)
from perceptjax.estimation.information import (
    binary_entropy,
    discrete_entropy,
    gaussian_entropy,
    gaussian_kl,
    kde_entropy,
    kl_divergence,
    mixed_kde_entropy,
    scott_bandwidth,
)
from perceptjax.estimation.particle import (
    ParticleBelief,
    ParticleFilter,
    effective_sample_size,
    particle_filter,
    resample,
    run_particle_filter,
    weighted_mean,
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
    "availability_update",
    "sequential_update",
    "ParticleBelief",
    "ParticleFilter",
    "effective_sample_size",
    "particle_filter",
    "resample",
    "run_particle_filter",
    "weighted_mean",
    "binary_entropy",
    "discrete_entropy",
    "gaussian_entropy",
    "gaussian_kl",
    "kde_entropy",
    "kl_divergence",
    "mixed_kde_entropy",
    "scott_bandwidth",
]
