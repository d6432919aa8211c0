"""TVLG policies, dynamics fitting, LQR-FLM, PI², PILQR, MDGPS and the GPS learner
(dissertation ch. 6); episodic REPS (ch. 5)."""

from perceptjax.control import (
    cost,
    diagnostics,
    dynamics,
    gps,
    lqr_flm,
    mdgps,
    pi2,
    pilqr,
    reps,
    rollout,
    tvlg,
)
from perceptjax.control.cost import ExactCost, RobustCost, RobustTerm, quadratize
from perceptjax.control.dynamics import GMM, fit_dynamics, fit_gmm
from perceptjax.control.gps import GPSState, PriorConfig
from perceptjax.control.lqr_flm import backward_pass
from perceptjax.control.mdgps import MDGPSConfig
from perceptjax.control.pi2 import pi2_temperature, pi2_update, pi2_weights
from perceptjax.control.pilqr import (
    LocalOptimizer,
    Model,
    PILQRConfig,
    fit_model,
    local_optimizer,
    lqr_flm_optimizer,
    pi2_optimizer,
    pilqr_optimizer,
)
from perceptjax.control.reps import REPSState, reps_learner
from perceptjax.control.tvlg import (
    Samples,
    TVLGDynamics,
    TVLGPolicy,
    init_policy,
    make_policy,
    pd_policy,
)

__all__ = [
    "GMM",
    "ExactCost",
    "GPSState",
    "LocalOptimizer",
    "MDGPSConfig",
    "Model",
    "PILQRConfig",
    "PriorConfig",
    "REPSState",
    "RobustCost",
    "RobustTerm",
    "Samples",
    "TVLGDynamics",
    "TVLGPolicy",
    "backward_pass",
    "cost",
    "diagnostics",
    "dynamics",
    "fit_dynamics",
    "fit_gmm",
    "fit_model",
    "gps",
    "init_policy",
    "pd_policy",
    "local_optimizer",
    "lqr_flm",
    "lqr_flm_optimizer",
    "make_policy",
    "mdgps",
    "pi2",
    "pi2_optimizer",
    "pi2_temperature",
    "pi2_update",
    "pi2_weights",
    "pilqr",
    "pilqr_optimizer",
    "quadratize",
    "reps",
    "reps_learner",
    "rollout",
    "tvlg",
]
