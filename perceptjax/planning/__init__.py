"""Active-perception decisions: observability-aware trajectory optimisation, occlusion-aware
tracking MPC, and information-driven action selection."""

from perceptjax.planning import action_selection, selfcal, tracking

__all__ = ["action_selection", "selfcal", "tracking"]
