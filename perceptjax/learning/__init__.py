"""Learners and adapters: baseline RL (brax.training PPO and SAC)."""

from perceptjax.learning import baselines

__all__ = ["baselines"]
