"""TVLG policies, dynamics fitting, LQR-FLM, PI², PILQR and MDGPS (dissertation ch. 6)."""

from perceptjax.control import cost, dynamics, lqr_flm, pi2, pilqr, rollout, tvlg
from perceptjax.control.cost import ExactCost, RobustCost, RobustTerm, quadratize
from perceptjax.control.dynamics import GMM, fit_dynamics, fit_gmm
from perceptjax.control.lqr_flm import backward_pass
from perceptjax.control.pi2 import pi2_temperature, pi2_update, pi2_weights
from perceptjax.control.pilqr import ConditionState, PILQRConfig, Samples, init_state, update
from perceptjax.control.tvlg import TVLGDynamics, TVLGPolicy, init_policy, make_policy

__all__ = [
    "GMM",
    "ConditionState",
    "ExactCost",
    "PILQRConfig",
    "RobustCost",
    "RobustTerm",
    "Samples",
    "TVLGDynamics",
    "TVLGPolicy",
    "backward_pass",
    "cost",
    "dynamics",
    "fit_dynamics",
    "fit_gmm",
    "init_policy",
    "init_state",
    "lqr_flm",
    "make_policy",
    "pi2",
    "pi2_temperature",
    "pi2_update",
    "pi2_weights",
    "pilqr",
    "quadratize",
    "rollout",
    "tvlg",
    "update",
]
