"""Small shared pure pieces: Gaussian beliefs, PSD-safe linear algebra, rotations, checks."""

from perceptjax.core.belief import GaussianBelief
from perceptjax.core.checks import check_index_set, check_rank, check_shape
from perceptjax.core.learner import Learner, iteration
from perceptjax.core.linalg import joseph_update, psd_solve, symmetrize
from perceptjax.core.rotations import (
    quat_exp,
    quat_from_rotation_matrix,
    quat_multiply,
    quat_normalize,
    quat_to_rotation_matrix,
    skew,
    so3_exp,
    so3_log,
)
from perceptjax.core.stats import welch

__all__ = [
    "GaussianBelief",
    "Learner",
    "iteration",
    "welch",
    "check_index_set",
    "check_rank",
    "check_shape",
    "joseph_update",
    "psd_solve",
    "quat_exp",
    "quat_from_rotation_matrix",
    "quat_multiply",
    "quat_normalize",
    "quat_to_rotation_matrix",
    "skew",
    "so3_exp",
    "so3_log",
    "symmetrize",
]
