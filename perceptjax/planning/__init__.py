"""Active-perception decisions: observability-aware trajectory optimisation."""

from perceptjax.planning import selfcal

__all__ = ["selfcal"]
