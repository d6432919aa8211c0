"""Learners and adapters: baseline RL (brax.training PPO and SAC); tactile features
(sparse coding, ST-HMP) and the regrasping policies of ch. 5."""

from perceptjax.learning import baselines, regrasp, sparse_coding, sthmp
from perceptjax.learning.sparse_coding import ksvd, omp, omp_batch
from perceptjax.learning.sthmp import STHMPConfig, tactile_image

__all__ = [
    "STHMPConfig",
    "baselines",
    "ksvd",
    "omp",
    "omp_batch",
    "regrasp",
    "sparse_coding",
    "sthmp",
    "tactile_image",
]
